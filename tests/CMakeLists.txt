include(GoogleTest)

# wetbed_test(NAME [LABEL]): one GoogleTest binary, its tests registered with ctest.
function(wetbed_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE wetbed_solver GTest::gtest_main PkgConfig::HDF5)
  target_compile_definitions(${name} PRIVATE
    WETBED_WORKER="$<TARGET_FILE:wetbed-worker>"
    WETBED_BENCH="$<TARGET_FILE:wetbed-bench>")
  # ctest runs tests in parallel; one OpenMP thread each avoids oversubscribing
  # the cores (tests that compare thread counts set their own). A single
  # variable only: gtest_discover_tests splits a ';' list into separate
  # property arguments.
  set(labels unit)
  if(ARGC GREATER 1)
    set(labels ${ARGV1})
  endif()
  gtest_discover_tests(${name} PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1" LABELS "${labels}"
                       DISCOVERY_TIMEOUT 30)
endfunction()

wetbed_test(test_force_laws)
wetbed_test(test_binary_collision)
wetbed_test(test_granular_gas)
wetbed_test(test_drag)
wetbed_test(test_fast_math)
# As the coupling's drag pass (solver/CMakeLists.txt): so that the test's F loop vectorizes too.
set_source_files_properties(test_fast_math.cpp PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
wetbed_test(test_scene)
# Checkpoint and result files: round trips and I/O errors.
wetbed_test(test_result_files)
# A unit test of a solver-internal piece (solver/src/core/balanced_split.hpp).
wetbed_test(test_load_balance)
target_include_directories(test_load_balance PRIVATE ${PROJECT_SOURCE_DIR}/solver/src)
wetbed_test(test_worker_cli)
# The worker's log of an attempt (worker/attempt_log.hpp), sent with FailJob / ReleaseJob.
wetbed_test(test_attempt_log)
target_link_libraries(test_attempt_log PRIVATE wetbed_worker_log)
add_dependencies(test_worker_cli wetbed-worker wetbed-bench)
target_link_libraries(test_worker_cli PRIVATE nlohmann_json::nlohmann_json)
# wetbed-bench accuracy --quick into a temporary directory (the report's files and CSV contract).
wetbed_test(test_bench_accuracy)
add_dependencies(test_bench_accuracy wetbed-bench)
# The replicated ladder's statistics (bench/ladder_stats.cpp) on synthetic inputs.
wetbed_test(test_ladder_stats)
target_sources(test_ladder_stats PRIVATE ${PROJECT_SOURCE_DIR}/bench/ladder_stats.cpp)
wetbed_test(test_gas)
wetbed_test(test_coupling)
# Branching a run: a restart with new numerical settings (docs/model.md, "Branching a run").
wetbed_test(test_branch)
wetbed_test(test_analysis)
wetbed_test(test_agglomerates)
wetbed_test(test_steady_state)
wetbed_test(test_sweep)
target_link_libraries(test_sweep PRIVATE wetbed_sweep)
target_compile_definitions(test_sweep PRIVATE WETBED_EXAMPLES="${PROJECT_SOURCE_DIR}/examples")
# Hard cases (docs/model.md section 6): quick enough for the default suite; `ctest -L hard` runs them alone.
wetbed_test(test_hard_cases hard)
# The DEM-only hard cases of section 6 live beside the DEM tests (label unit);
# these entries put them under `ctest -L hard` too (the default suite then runs
# them twice: as Suite.Test and as hard.Suite.Test). Each must report exactly
# one passed test, so a filter that matches nothing (a renamed test) fails.
add_test(NAME hard.TimeStep.StiffContactRunsWithTheSmallerStep COMMAND $<TARGET_FILE:test_binary_collision>
         --gtest_filter=TimeStep.StiffContactRunsWithTheSmallerStep)
add_test(NAME hard.TimeStep.RefusedAboveATenthOfTheCollisionTimeWithTheLimit COMMAND $<TARGET_FILE:test_binary_collision>
         --gtest_filter=TimeStep.RefusedAboveATenthOfTheCollisionTimeWithTheLimit)
add_test(NAME hard.LiquidTransfer.TotalLiquidConservedOverALongRun COMMAND $<TARGET_FILE:test_granular_gas>
         --gtest_filter=LiquidTransfer.TotalLiquidConservedOverALongRun)
set_tests_properties(hard.TimeStep.StiffContactRunsWithTheSmallerStep
                     hard.TimeStep.RefusedAboveATenthOfTheCollisionTimeWithTheLimit
                     hard.LiquidTransfer.TotalLiquidConservedOverALongRun
                     PROPERTIES LABELS hard ENVIRONMENT OMP_NUM_THREADS=1
                     PASS_REGULAR_EXPRESSION "\\[  PASSED  \\] 1 test\\.")
wetbed_test(test_store)
# The test also opens the database file directly (schema version, WAL, a second writer).
find_package(SQLite3 REQUIRED)
target_link_libraries(test_store PRIVATE wetbed_submission SQLite::SQLite3)
wetbed_test(test_proto)
target_link_libraries(test_proto PRIVATE wetbed_proto)
# The real wetbed-server over loopback (started per test on a free port), plus
# unit tests of the server's pieces (wetbed_server_core).
wetbed_test(test_server)
target_link_libraries(test_server PRIVATE wetbed_proto wetbed_health_proto wetbed_server_core)
target_compile_definitions(test_server PRIVATE WETBED_SERVER="$<TARGET_FILE:wetbed-server>")
add_dependencies(test_server wetbed-server)
# The client's text formatting: display widths, aligned tables, CSV, replicates (client/format.hpp).
wetbed_test(test_client_format)
target_link_libraries(test_client_format PRIVATE wetbed_client_format)
# The service end to end with real processes on loopback (tests/e2e/service.sh).
add_test(NAME e2e.service COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/service.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.service PROPERTIES LABELS e2e TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
# The client as people use it: watch, status, results, download, plot, bundle (tests/e2e/client.sh).
add_test(NAME e2e.client COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/client.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.client PROPERTIES LABELS e2e TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")
# Issue 25's server restart under short leases, a killed worker's kept result,
# and jobs above a worker's --max-memory (tests/e2e/resilience.sh).
add_test(NAME e2e.resilience COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/resilience.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.resilience PROPERTIES LABELS e2e TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")
# A sweep's start_from: a stored job's checkpoint branched by a worker (tests/e2e/branch.sh).
add_test(NAME e2e.branch COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/branch.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.branch PROPERTIES LABELS e2e TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")
# scripts/validation-report.py on a small validation sweep (tests/e2e/validation_report.sh).
add_test(NAME e2e.validation_report COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/validation_report.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.validation_report PROPERTIES LABELS e2e TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=1")
# wetbed-bench accuracy --server: the --quick ladder through a server equals the local one (tests/e2e/accuracy_server.sh).
add_test(NAME e2e.accuracy_server COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/accuracy_server.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.accuracy_server PROPERTIES LABELS e2e TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
# Workers under Slurm on a private one-node cluster (tests/e2e/slurm.sh; needs
# root and Debian's Slurm and munge, else it reports itself skipped). It runs
# alone: it gives the cluster every core, and its walltime case must not be
# starved.
add_test(NAME e2e.slurm COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/slurm.sh $<TARGET_FILE_DIR:wetbed-server>)
set_tests_properties(e2e.slurm PROPERTIES LABELS "e2e;slurm" TIMEOUT 900 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE
                     ENVIRONMENT "OMP_NUM_THREADS=1")
# The Python package wetbed (build/python, client/python/): its pieces without
# a server (tests/python/test_package.py), and end to end against a real server
# and worker, with proto/README.md's command for Python stubs
# (tests/e2e/python_package.sh).
if(TARGET wetbed_python)
  add_test(NAME python.package COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/test_package.py)
  set_tests_properties(python.package PROPERTIES LABELS python TIMEOUT 60
                       ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1")
  add_test(NAME e2e.python COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/python_package.sh
                                   $<TARGET_FILE_DIR:wetbed-server> ${CMAKE_BINARY_DIR}/python)
  set_tests_properties(e2e.python PROPERTIES LABELS "e2e;python" TIMEOUT 300
                       ENVIRONMENT "OMP_NUM_THREADS=1;PYTHONDONTWRITEBYTECODE=1")
endif()
# The command lines of wetbed, wetbed-server and wetbed-worker without a server:
# usage errors exit 2 naming the word, --help exits 0 (tests/e2e/client_cli.sh).
add_test(NAME client.cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/client_cli.sh $<TARGET_FILE_DIR:wetbed>)
set_tests_properties(client.cli PROPERTIES LABELS e2e TIMEOUT 60)
# `wetbed workers slurm --dry-run`: the batch script and the option checks, without Slurm.
# wetbed-bench's command line (CLI11): usage errors exit 2 naming the benchmark and the flag,
# --help per benchmark, nothing timed (tests/e2e/bench_cli.sh).
add_test(NAME bench.cli COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/bench_cli.sh $<TARGET_FILE_DIR:wetbed-bench>)
set_tests_properties(bench.cli PROPERTIES LABELS e2e TIMEOUT 60 ENVIRONMENT "OMP_NUM_THREADS=1")
add_test(NAME client.workers_slurm COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e/workers_slurm_cli.sh $<TARGET_FILE_DIR:wetbed>)
set_tests_properties(client.workers_slurm PROPERTIES LABELS e2e TIMEOUT 60)
