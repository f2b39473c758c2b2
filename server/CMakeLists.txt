# The sweep-file parser and expander (the gRPC server will link it).
add_library(wetbed_sweep STATIC sweep.cpp)
target_include_directories(wetbed_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_sweep PUBLIC wetbed_solver PRIVATE tomlplusplus::tomlplusplus)
