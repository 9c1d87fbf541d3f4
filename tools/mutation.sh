#!/usr/bin/env bash
# Mutation testing with mutmut 3 (docs/testing.md); prints the table per module.
#   tools/mutation.sh ci            the safety-critical part: driver core and protocol validation (CI runs this)
#   tools/mutation.sh release       every module of [tool.mutmut] only_mutate (before a release)
#   tools/mutation.sh MODULE ...    chosen modules, e.g. services.learner protocol.codec
#                                   MODULE:PART,... only those parts: a Class, a Class.method or a function,
#                                   e.g. tools.record.reader:SeqGaps services.somq.map:SomQ.reward,_neighbours
# MUTATION_TESTS="tests/unit/test_x.py ..." limits the tests (ci: the modules' own unit tests; else all unit tests).
# MUTATION_SKIP="word ..." leaves out the tests whose id contains a word (e.g. a long learning test).
# MUTMUT_MIN=90 makes it fail when a module's kill rate (equivalent mutants set apart) is lower.
# mutmut copies the sources to mutants/ (ignored by git) and runs the unit tests against each mutant.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
case "${1:-ci}" in
    ci) set -- services.driver protocol.codec protocol.compiled protocol.fields  # judged by their own tests:
        export MUTATION_TESTS="${MUTATION_TESTS-tests/unit/test_driver tests/unit/test_protocol.py tests/unit/test_compiled_edges.py \
            tests/unit/test_compiled.py tests/unit/test_codec_helpers.py}" ;;
    release) set -- services.driver protocol.codec protocol.compiled protocol.fields services.odometry \
                 services.obstacles services.somq.map services.somq.rules services.learner services.goals tools.record.reader:SeqGaps ;;
esac
rm -rf mutants  # a fresh copy: results never come from older sources or tests
globs=()
for m in "$@"; do  # MODULE, or MODULE:PART,PART with PART a Class, a Class.method or a function
    [[ "$m" != *:* ]] && { globs+=("$m.*"); continue; }
    IFS=, read -ra parts <<< "${m#*:}"
    for p in "${parts[@]}"; do
        case "$p" in
            *.*) globs+=("${m%%:*}.xǁ${p%%.*}ǁ${p#*.}__mutmut_*") ;;
            [A-Z]*) globs+=("${m%%:*}.xǁ${p}ǁ*") ;;
            *) globs+=("${m%%:*}.x_${p}__mutmut_*") ;;
        esac
    done
done
"$(dirname "$PY")/mutmut" run "${globs[@]}" > mutants.log 2>&1 || { tail -n 40 mutants.log; exit 1; }
mv mutants.log mutants/run.log
"$PY" -m tests.mutation.summary ${MUTMUT_MIN:+--min "$MUTMUT_MIN"} "$@"
