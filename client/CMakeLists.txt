# The client depends only on the API (proto/) and wetbed_common (SHA-256,
# shared with the server), not on the solver.
# Its text formatting (widths, tables, CSV, statistics) and the plot axis
# parser are a library of their own, unit-tested by tests/test_client_format.cpp.
add_library(wetbed_client_format STATIC format.cpp plot_axis.cpp)
target_include_directories(wetbed_client_format PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# main.cpp: global options and dispatch; client.cpp and json.cpp: what the
# commands share; commands/: one file per command family.
add_executable(wetbed main.cpp client.cpp json.cpp help.cpp workers_slurm.cpp
               commands/submit.cpp commands/status_watch.cpp commands/results.cpp commands/download.cpp
               commands/cancel_retry.cpp commands/bundle.cpp commands/plot.cpp)
target_include_directories(wetbed PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(wetbed PRIVATE wetbed_proto wetbed_common wetbed_cli wetbed_client_format nlohmann_json::nlohmann_json)
# The Python package wetbed (build/python/wetbed; client/python/CMakeLists.txt).
add_subdirectory(python)
