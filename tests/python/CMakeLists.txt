# The Python package's tests (client/python): pytest against the real server
# on loopback, with the package and its generated stubs from <build>/python;
# the browser view in headless Chromium (test_view.py: its screenshots go to
# <build>/tests/python/artifacts).
add_test(NAME python_client
         COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}
                 --basetemp=${CMAKE_CURRENT_BINARY_DIR}/work)
set_tests_properties(python_client PROPERTIES TIMEOUT 900 ENVIRONMENT
  "PYTHONPATH=${CMAKE_BINARY_DIR}/python;GRANFLOW_SERVER_BIN=$<TARGET_FILE:granflow-server>;OMP_NUM_THREADS=1;GRANFLOW_TEST_ARTIFACTS=${CMAKE_CURRENT_BINARY_DIR}/artifacts")

# The package installed as a user installs it (pip, a virtual environment on
# Debian's packages, no download), its client tests run on the installed copy.
add_test(NAME python_package
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/package_check.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_BINARY_DIR}/package $<TARGET_FILE:granflow-server>)
set_tests_properties(python_package PROPERTIES TIMEOUT 900)
