add_executable(wetbed-bench main.cpp accuracy.cpp)
target_link_libraries(wetbed-bench PRIVATE wetbed_solver nlohmann_json::nlohmann_json)
