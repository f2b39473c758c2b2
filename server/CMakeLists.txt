# The sweep-file parser and expander (the gRPC server will link it).
add_library(wetbed_sweep STATIC sweep.cpp)
target_include_directories(wetbed_sweep PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_sweep PUBLIC wetbed_solver PRIVATE tomlplusplus::tomlplusplus)

# The persistent job store (SQLite): sweeps, jobs, leases, attempts, results.
# No gRPC and no sweep files: it stores sweeps already expanded (NewSweep);
# the server's gRPC layer calls it.
find_package(SQLite3 REQUIRED)
add_library(wetbed_store STATIC store.cpp)
target_include_directories(wetbed_store PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_store PUBLIC wetbed_solver wetbed_common PRIVATE SQLite::SQLite3 nlohmann_json::nlohmann_json)

# A sweep file made into the store's NewSweep: parse and expand (wetbed_sweep),
# then store (wetbed_store).
add_library(wetbed_submission STATIC submission.cpp)
target_include_directories(wetbed_submission PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_submission PUBLIC wetbed_store wetbed_sweep PRIVATE nlohmann_json::nlohmann_json)

# The gRPC server: the services of proto/ over the store, bearer tokens,
# typed specs as sweep files, result files (wetbed_server_core), and the executable wetbed-server.
add_library(wetbed_server_core STATIC services.cpp convert.cpp spec_toml.cpp tokens.cpp)
target_include_directories(wetbed_server_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed_server_core PUBLIC wetbed_submission wetbed_common wetbed_proto PRIVATE nlohmann_json::nlohmann_json)

add_executable(wetbed-server server_main.cpp)
target_link_libraries(wetbed-server PRIVATE wetbed_server_core wetbed_cli wetbed_grpc_reflection)
if(WETBED_HAVE_GRPC_REFLECTION)
  target_compile_definitions(wetbed-server PRIVATE WETBED_HAVE_GRPC_REFLECTION)
endif()
