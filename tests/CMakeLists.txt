find_package(GTest REQUIRED)
include(GoogleTest)

add_library(radbake_test_support STATIC support/gltf_builder.cpp)
target_include_directories(radbake_test_support PUBLIC support)
target_link_libraries(radbake_test_support PUBLIC radbake_engine PRIVATE TinyGLTF::TinyGLTF)
target_compile_definitions(radbake_test_support PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(radbake_unit_tests
  unit/analytic_test.cpp
  unit/elements_test.cpp
  unit/loader_test.cpp
  unit/settings_test.cpp
  unit/cornell_test.cpp
  unit/gpu_test.cpp
  unit/gpu_solver_test.cpp
  unit/service_unit_test.cpp
  unit/effects_test.cpp
  unit/stop_test.cpp
  unit/checkpoint_test.cpp
  unit/outputs_test.cpp
  unit/pipeline_cache_test.cpp
  unit/image_io_test.cpp
  unit/gltf_pack_test.cpp
  unit/two_sided_test.cpp
  unit/environment_test.cpp
)
target_link_libraries(radbake_unit_tests PRIVATE radbake_test_support radbake_daemon_support radbake_engine radbake_gpu radbake_shader_headers radbake_service GTest::gtest_main
  PNG::PNG)
target_compile_definitions(radbake_unit_tests PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  RADBAKE_SERVER_BINARY="$<TARGET_FILE:radbake-server>" RADBAKE_ARTIFACT_DIR="${CMAKE_BINARY_DIR}/test-artifacts")
# The Khronos glTF Validator runs under Node.js from web/node_modules (npm ci of the page's build):
# without the page the test that uses it says why it is skipped.
if(TARGET radbake_web)
  target_compile_definitions(radbake_unit_tests PRIVATE RADBAKE_NODE="${NODE_EXECUTABLE}")
  add_dependencies(radbake_unit_tests radbake_web)
endif()
add_dependencies(radbake_unit_tests radbake-server)
# LeakSanitizer's options for every test binary. intercept_tls_get_addr=0: Debian 12's
# libasan (GCC 12) records the dynamic TLS blocks of dlopen'ed libraries (lavapipe, the validation
# layer) from __tls_get_addr, and with glibc 2.36 it can record a garbage range; its leak check at
# exit then reads it and dies ("Tracer caught signal 11", "DTLS 11 at 0x000100008811-...") after
# the test itself passed. Seen on Backends/EffectsAgree.AGroundPlaneNeedsNoVisibility/vulkan under
# ctest, every time, once the shooters became a texel buffer (28053b0). Without the interception
# dynamic TLS is not scanned for pointers; those libraries' leaks are suppressed anyway.
set(RADBAKE_LSAN_OPTIONS "suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp:intercept_tls_get_addr=0")
gtest_discover_tests(radbake_unit_tests DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}")
target_compile_options(radbake_unit_tests PRIVATE -Wno-missing-field-initializers)

# The service end to end: real daemon and client processes on loopback (tests/integration).
add_library(radbake_daemon_support STATIC support/daemon.cpp)
target_include_directories(radbake_daemon_support PUBLIC support)
target_link_libraries(radbake_daemon_support PUBLIC Boost::boost Threads::Threads GTest::gtest)
target_compile_definitions(radbake_daemon_support PRIVATE
  RADBAKE_SERVER_BINARY="$<TARGET_FILE:radbake-server>" RADBAKE_CLIENT_BINARY="$<TARGET_FILE:radbake>")

add_executable(radbake_service_tests integration/service_test.cpp)
target_link_libraries(radbake_service_tests PRIVATE radbake_daemon_support radbake_test_support radbake_proto radbake_service GTest::gtest_main)
target_compile_definitions(radbake_service_tests PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  RADBAKE_SERVER_BINARY="$<TARGET_FILE:radbake-server>")
add_dependencies(radbake_service_tests radbake-server radbake)
gtest_discover_tests(radbake_service_tests DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}" TIMEOUT 600)
# The farm (issue 18): three daemons on a nats-server the test starts; skipped without nats-server.
add_executable(radbake_farm_tests integration/farm_test.cpp)
target_link_libraries(radbake_farm_tests PRIVATE radbake_daemon_support radbake_test_support radbake_proto GTest::gtest_main)
target_compile_definitions(radbake_farm_tests PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  RADBAKE_SERVER_BINARY="$<TARGET_FILE:radbake-server>")
add_dependencies(radbake_farm_tests radbake-server radbake)
gtest_discover_tests(radbake_farm_tests DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}" TIMEOUT 600)

# The one test that compares two timings runs with nothing beside it.
add_test(NAME ServiceTimingTest.StalledSubscriberDoesNotSlowTheBake
  COMMAND radbake_service_tests --gtest_filter=ServiceTest.StalledSubscriberDoesNotSlowTheBake)
set_tests_properties(ServiceTimingTest.StalledSubscriberDoesNotSlowTheBake PROPERTIES RUN_SERIAL TRUE TIMEOUT 600
  ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS};RADBAKE_TIMING_TEST=1")

# The engine/service seam (server/engine/bake_session.h): the service includes no other engine
# header and nothing of Vulkan, and JobService::run stays on one screen.
add_test(NAME SeamTest.ServiceSeesOnlyTheBakeSession
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -P ${CMAKE_CURRENT_SOURCE_DIR}/seam/seam_check.cmake)
# Numerical stability: extreme reflectance, scale, emission and geometry on both backends (tests/stability).
add_executable(radbake_stability_tests
  stability/furnace_test.cpp
  stability/contact_test.cpp
  stability/scale_test.cpp
  stability/geometry_test.cpp
  stability/degenerate_test.cpp
  stability/tail_test.cpp
)
target_link_libraries(radbake_stability_tests PRIVATE radbake_test_support radbake_engine radbake_gpu GTest::gtest_main)
target_compile_definitions(radbake_stability_tests PRIVATE RADBAKE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# One OpenMP thread: the scenes are small (at most ~2k elements), so the reference's per-shot
# parallel loop costs more in barriers than it saves, and far more when ctest -j or another build
# shares the cores (a 0.5 s furnace took 45 s with two threads on two busy cores). Each receiver
# is written by one thread and the sums are sequential, so the results do not depend on it.
gtest_discover_tests(radbake_stability_tests DISCOVERY_TIMEOUT 60
  PROPERTIES ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}" ENVIRONMENT_MODIFICATION "OMP_NUM_THREADS=set:1")
target_compile_options(radbake_stability_tests PRIVATE -Wno-missing-field-initializers)

# The web page in a real browser (web/test/page.test.mjs): Playwright (playwright-core) driving
# Debian's chromium, headless, against the real daemon on loopback. Needs the page built and
# chromium installed (deploy/setup-debian.sh installs it).
if(TARGET radbake_web)
  find_program(CHROMIUM_EXECUTABLE NAMES chromium chromium-browser)
  if(CHROMIUM_EXECUTABLE)
    add_test(NAME BrowserTest.WatchABakeInThePage COMMAND ${NODE_EXECUTABLE} ${PROJECT_SOURCE_DIR}/web/test/page.test.mjs)
    set_tests_properties(BrowserTest.WatchABakeInThePage PROPERTIES TIMEOUT 900
      ENVIRONMENT "RADBAKE_SERVER_BIN=$<TARGET_FILE:radbake-server>;RADBAKE_WEB_DIR=${RADBAKE_WEB_DIR};RADBAKE_SCENE=${PROJECT_SOURCE_DIR}/scenes/cornell_box.glb;CHROMIUM=${CHROMIUM_EXECUTABLE};RADBAKE_ARTIFACTS=${CMAKE_BINARY_DIR}/test-artifacts/browser;LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}")
  else()
    message(WARNING "radbake: chromium not found: the browser test (BrowserTest.WatchABakeInThePage) is not run; deploy/setup-debian.sh installs it")
  endif()
endif()

# The deploy/ manifests (docs/farm.md): `systemd-analyze verify` on the units (ExecStart pointed at
# this build's radbake-server), the Kubernetes manifests parsed and cross-checked, the container
# recipes read, and every daemon flag they pass found in `radbake-server serve --help`
# (tests/deploy/check_deploy.py). Debian's python3 first: it is the one python3-yaml is for
# (deploy/setup-debian.sh). Without systemd-analyze the units are not verified and the test is
# skipped (exit 77), saying so.
find_program(RADBAKE_DEPLOY_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(RADBAKE_DEPLOY_PYTHON NAMES python3)
find_program(SYSTEMD_ANALYZE_EXECUTABLE NAMES systemd-analyze)
if(RADBAKE_DEPLOY_PYTHON)
  set(deploy_check_args --server $<TARGET_FILE:radbake-server> --root ${PROJECT_SOURCE_DIR})
  if(SYSTEMD_ANALYZE_EXECUTABLE)
    list(APPEND deploy_check_args --systemd-analyze ${SYSTEMD_ANALYZE_EXECUTABLE})
  else()
    # The script looks on PATH itself, finds none either, and skips the units' check.
    message(WARNING "radbake: systemd-analyze not found: DeployTest.ManifestsAreValid skips the units' check and reports itself skipped")
  endif()
  add_test(NAME DeployTest.ManifestsAreValid
    COMMAND ${RADBAKE_DEPLOY_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/check_deploy.py ${deploy_check_args})
  set_tests_properties(DeployTest.ManifestsAreValid PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300
    ENVIRONMENT "LSAN_OPTIONS=${RADBAKE_LSAN_OPTIONS}")
else()
  message(WARNING "radbake: python3 not found: the deploy/ manifests' test (DeployTest.ManifestsAreValid) is not run")
endif()
