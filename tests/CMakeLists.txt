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
