#!/usr/bin/env bash
# Coverage of the whole suite, the service processes it starts included (docs/testing.md).
#   tools/coverage.sh [pytest args]   e.g. tools/coverage.sh tests/unit
# Python processes started by the tests measure themselves ([tool.coverage.run] patch = ["subprocess"]),
# each into its own data file under .coverage-data/; they are combined into one report at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
export COVERAGE_FILE="$PWD/.coverage-data/coverage"  # absolute: subprocesses run in other folders
rm -rf .coverage-data
mkdir -p .coverage-data
status=0
"$PY" -m coverage run -m pytest -q "$@" || status=$?
"$PY" -m coverage combine -q
"$PY" -m coverage report
exit $status
