cmake_minimum_required(VERSION 3.25)
project(bounce VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -ffp-contract=off: the scalar reference must round exactly where it says (docs/ACCURACY.md);
# a compiler that fuses a*b+c on its own would change its bits on FMA targets.
add_compile_options(-Wall -Wextra -ffp-contract=off)
include(cmake/sanitizers.cmake)  # BOUNCE_SANITIZE: ASan + UBSan builds

option(BOUNCE_BUILD_TESTS "Build the Catch2 test suite" ON)

find_package(OpenCL REQUIRED)
find_package(OpenEXR 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(OpenMP REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(tinyobjloader REQUIRED)
find_package(PNG REQUIRED)

# Kernels: each family (reflect.cl, intersect.cl, render.cl) becomes a raw string in a generated
# source, with the files it includes inlined (cmake/embed_kernels.cmake); any file under kernels/
# rebuilds it. kernels/shared/ holds the layouts the host includes too.
file(GLOB_RECURSE kernel_paths CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/kernels/*")
set(embedded "${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_kernels.cpp")
add_custom_command(
  OUTPUT "${embedded}"
  COMMAND ${CMAKE_COMMAND} -DKERNEL_DIR=${CMAKE_CURRENT_SOURCE_DIR}/kernels -DOUTPUT=${embedded}
          "-DKERNELS=reflect.cl;intersect.cl;render.cl" -P ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_kernels.cmake
  DEPENDS ${kernel_paths} ${CMAKE_CURRENT_SOURCE_DIR}/cmake/embed_kernels.cmake
  COMMENT "Embedding OpenCL kernels"
  VERBATIM)

add_library(bounce
  src/bounce/core/kernel_source.cpp
  src/bounce/core/runtime.cpp
  src/bounce/core/launch.cpp
  src/bounce/core/stream.cpp
  src/bounce/reflect/reflect.cpp
  src/bounce/accuracy/models.cpp
  src/bounce/accuracy/bounds.cpp
  src/bounce/accuracy/report.cpp
  src/bounce/accuracy/rays.cpp
  src/bounce/accuracy/check.cpp
  src/bounce/io/atomic_file.cpp
  src/bounce/io/input_file.cpp
  src/bounce/io/npy.cpp
  src/bounce/io/npy_header.cpp
  src/bounce/io/exr_io.cpp
  src/bounce/io/exr_write.cpp
  src/bounce/io/image_out.cpp
  src/bounce/geometry/scene.cpp
  src/bounce/geometry/scene_json.cpp
  src/bounce/geometry/scene_obj.cpp
  src/bounce/geometry/scene_gen.cpp
  src/bounce/geometry/bvh.cpp
  src/bounce/geometry/intersect.cpp
  src/bounce/geometry/ray_order.cpp
  src/bounce/render/render_scene.cpp
  src/bounce/render/render.cpp
  src/bounce/render/sky_map.cpp
  "${embedded}")
# kernels/: the host includes "shared/<layout>.h", the headers the kernels compile too.
target_include_directories(bounce PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR}/kernels)
target_link_libraries(bounce PUBLIC OpenCL::OpenCL OpenEXR::OpenEXR OpenEXR::OpenEXRCore
                             nlohmann_json::nlohmann_json PRIVATE tinyobjloader::tinyobjloader)
# OpenMP: the host codecs of the compact reflect variants (src/bounce/reflect/reflect.cpp).
target_link_libraries(bounce PRIVATE OpenMP::OpenMP_CXX)
# libpng: the sRGB preview of `bounce render` (src/bounce/io/image_out.cpp).
target_link_libraries(bounce PRIVATE PNG::PNG)
target_compile_definitions(bounce PUBLIC CL_TARGET_OPENCL_VERSION=120)

add_subdirectory(bench)

add_executable(bounce_cli src/cli/main.cpp src/cli/cmd_reflect.cpp src/cli/cmd_check.cpp
                          src/cli/cmd_bench.cpp src/cli/cmd_intersect.cpp src/cli/cmd_render.cpp)
set_target_properties(bounce_cli PROPERTIES OUTPUT_NAME bounce)
target_link_libraries(bounce_cli PRIVATE bounce bounce_bench CLI11::CLI11)

# The environment map of scenes/chrome.json, scenes/sky.exr, is made by this program
# (`bounce_make_sky scenes/sky.exr`); test_render checks the shipped file against it.
add_executable(bounce_make_sky src/tools/make_sky.cpp)
target_link_libraries(bounce_make_sky PRIVATE bounce)

if(BOUNCE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# libFuzzer programs for the file readers: a clang build of its own (tests/fuzz/CMakeLists.txt).
option(BOUNCE_FUZZ "Build the libFuzzer targets (needs clang; see scripts/fuzz.sh)" OFF)
if(BOUNCE_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
