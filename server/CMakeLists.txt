# The sweep-file parser and expander (the gRPC server will link it).
add_library(wetbed_sweep STATIC sweep.cpp)
target_include_directories(wetbed_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_sweep PUBLIC wetbed_solver PRIVATE tomlplusplus::tomlplusplus)

# The persistent job store (SQLite): sweeps, jobs, leases, attempts, results.
# No gRPC; the server's gRPC layer calls it.
find_package(SQLite3 REQUIRED)
add_library(wetbed_store STATIC store.cpp)
target_include_directories(wetbed_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_store PUBLIC wetbed_sweep PRIVATE SQLite::SQLite3)
