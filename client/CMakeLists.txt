# The client depends only on the API (proto/) and wetbed_common (SHA-256,
# shared with the server), not on the solver.
# Its text formatting (widths, tables, CSV, statistics) is a library of its
# own, unit-tested by tests/test_client_format.cpp.
add_library(wetbed_client_format STATIC format.cpp)
target_include_directories(wetbed_client_format PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(wetbed main.cpp help.cpp workers_slurm.cpp)
target_link_libraries(wetbed PRIVATE wetbed_proto wetbed_common wetbed_client_format)
# The Python package wetbed (build/python/wetbed; client/python/CMakeLists.txt).
add_subdirectory(python)
