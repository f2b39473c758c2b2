# The client depends only on the API (proto/); the one helper it shares with
# the solver, SHA-256, is the small wetbed_sha256 library, not the solver.
add_executable(wetbed main.cpp workers_slurm.cpp)
target_link_libraries(wetbed PRIVATE wetbed_proto wetbed_sha256)
# The Python package wetbed (build/python/wetbed; client/python/CMakeLists.txt).
add_subdirectory(python)
