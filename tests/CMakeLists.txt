find_package(Catch2 2 REQUIRED)
include(Catch)

add_library(bounce_test_main STATIC test_main.cpp)
target_link_libraries(bounce_test_main PUBLIC bounce Catch2::Catch2)
target_compile_definitions(bounce_test_main PUBLIC
  BOUNCE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  BOUNCE_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")

# bounce_test(<name> <sources...>): one Catch2 executable, each TEST_CASE registered with CTest.
function(bounce_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE bounce_test_main)
  catch_discover_tests(${name} PROPERTIES TIMEOUT 300)
endfunction()

# -- test executables (one per area) --
add_executable(readme_example readme_example.cpp)
target_link_libraries(readme_example PRIVATE bounce)
add_test(NAME readme_example COMMAND readme_example)
bounce_test(test_readme test_readme.cpp)
bounce_test(test_reflect_paths test_reflect_paths.cpp)
bounce_test(test_cli test_cli.cpp)
target_compile_definitions(test_cli PRIVATE BOUNCE_CLI="$<TARGET_FILE:bounce_cli>")
add_dependencies(test_cli bounce_cli)
bounce_test(test_npy test_npy.cpp)
bounce_test(test_exr test_exr.cpp)
bounce_test(test_reflect test_reflect.cpp)
bounce_test(test_bench test_bench.cpp)
target_link_libraries(test_bench PRIVATE bounce_bench)
bounce_test(test_scene test_scene.cpp)
bounce_test(test_bvh test_bvh.cpp)
bounce_test(test_intersect test_intersect.cpp)
bounce_test(test_render test_render.cpp)
target_compile_definitions(test_render PRIVATE BOUNCE_CLI="$<TARGET_FILE:bounce_cli>")
add_dependencies(test_render bounce_cli)
bounce_test(test_fuzz_regressions test_fuzz_regressions.cpp fuzz/entries.cpp)
bounce_test(test_launch test_launch.cpp)
bounce_test(test_robustness test_robustness.cpp)
target_compile_definitions(test_robustness PRIVATE BOUNCE_CLI="$<TARGET_FILE:bounce_cli>")
add_dependencies(test_robustness bounce_cli)
bounce_test(test_memory test_memory.cpp)
target_compile_definitions(test_memory PRIVATE BOUNCE_CLI="$<TARGET_FILE:bounce_cli>")
add_dependencies(test_memory bounce_cli)

# The mutation harness's list (docs/MUTATION.md): every mutant's original text must still occur
# exactly once in its kernel file, so a kernel edit that breaks a mutant fails the suite.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
    add_test(NAME mutants_list COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/mutate.py --list)
endif()
