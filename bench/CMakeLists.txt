# The benchmark code behind `bounce bench`. The peers are built as a user would build their own loop:
# -O3 -march=native with OpenMP over all cores.
add_library(bounce_bench STATIC reflect_bench.cpp peers.cpp)
target_include_directories(bounce_bench PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(bounce_bench PUBLIC bounce OpenMP::OpenMP_CXX)
set_source_files_properties(peers.cpp PROPERTIES COMPILE_OPTIONS "-O3;-march=native")
