add_executable(wetbed-bench main.cpp accuracy.cpp ladder_stats.cpp ladder_service.cpp bench_cli.cpp)
target_link_libraries(wetbed-bench PRIVATE wetbed_solver wetbed_cli nlohmann_json::nlohmann_json)
