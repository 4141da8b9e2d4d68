# libFuzzer programs for the readers of untrusted files (entries.hpp), one per reader. Configure a
# build directory of its own with clang (libFuzzer is clang's):
#
#   cmake -S . -B build-fuzz -DCMAKE_CXX_COMPILER=clang++-14 -DBOUNCE_FUZZ=ON -DBOUNCE_BUILD_TESTS=OFF
#   cmake --build build-fuzz --target bounce_fuzzers -j2
#
# scripts/fuzz.sh does that and runs each program for a bounded time on the seeds in corpus/.
# The bounce library is instrumented for coverage and built with the sanitizers too, so that a bad
# read inside it is caught where it happens, not later.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "BOUNCE_FUZZ needs clang (libFuzzer): configure with "
                      "-DCMAKE_CXX_COMPILER=clang++-14; this build uses ${CMAKE_CXX_COMPILER_ID}")
endif()

set(sanitizers -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_compile_options(bounce PRIVATE -fsanitize=fuzzer-no-link ${sanitizers} -g1)

add_library(bounce_fuzz_entries STATIC entries.cpp)
target_link_libraries(bounce_fuzz_entries PUBLIC bounce)
target_compile_options(bounce_fuzz_entries PRIVATE -fsanitize=fuzzer-no-link ${sanitizers} -g1)
target_compile_definitions(bounce_fuzz_entries PRIVATE BOUNCE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

set(BOUNCE_FUZZ_TARGETS scene obj exr_vectors exr_envmap npy)
add_custom_target(bounce_fuzzers)
foreach(target IN LISTS BOUNCE_FUZZ_TARGETS)
  add_executable(fuzz_${target} fuzz_main.cpp)
  target_compile_definitions(fuzz_${target} PRIVATE BOUNCE_FUZZ_TARGET="${target}")
  target_compile_options(fuzz_${target} PRIVATE -fsanitize=fuzzer ${sanitizers} -g1)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer ${sanitizers})
  target_link_libraries(fuzz_${target} PRIVATE bounce_fuzz_entries)
  add_dependencies(bounce_fuzzers fuzz_${target})
endforeach()
