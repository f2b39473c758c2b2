add_executable(wetbed-worker main.cpp serve.cpp)
target_link_libraries(wetbed-worker PRIVATE wetbed_solver wetbed_proto wetbed_cli)
