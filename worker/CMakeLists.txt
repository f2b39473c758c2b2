# The worker's log of an attempt (attempt_log.hpp), apart so that tests link it.
add_library(wetbed_worker_log STATIC attempt_log.cpp)
target_include_directories(wetbed_worker_log PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

add_executable(wetbed-worker main.cpp serve.cpp)
target_link_libraries(wetbed-worker PRIVATE wetbed_solver wetbed_proto wetbed_cli wetbed_worker_log)
