# The client depends only on the API (proto/); the one helper it shares with
# the solver, SHA-256, is compiled in directly rather than linking the solver.
add_executable(wetbed main.cpp workers_slurm.cpp ${PROJECT_SOURCE_DIR}/solver/src/sha256.cpp)
target_include_directories(wetbed PRIVATE ${PROJECT_SOURCE_DIR}/solver/include)
target_link_libraries(wetbed PRIVATE wetbed_proto)
# The Python package wetbed (build/python/wetbed; client/python/CMakeLists.txt).
add_subdirectory(python)
