# Quick start: `make demo` and `make test`. Both create .venv if it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-long bench compare clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/autotune demo --out results/demo
	@echo ""
	@echo "The main job: studies/dc_motor_20pct.toml (64 perturbed motors + the nominal one, 6 strategies, 2 workers;"
	@echo "a re-run resumes from results/dc_motor_20pct/results.sqlite)"
	MPLBACKEND=Agg $(VENV)/bin/autotune batch studies/dc_motor_20pct.toml --out results/dc_motor_20pct --jobs 2

test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest -n 2 -q --durations=25

# The property tests and fuzzers at scale (>= 10,000 examples per property, the tune property 3,000; several
# hours on 2 cores: the hostile-loop and tune properties ~3-4 h each), then results/benchmarks/properties.md. Interrupted, it resumes: the properties
# finished on the same code are kept in results/benchmarks/properties_long.jsonl and not run again.
test-long: $(STAMP)
	MPLBACKEND=Agg HYPOTHESIS_PROFILE=long $(PY) -m tests.properties.report --profile long

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) -m benchmarks

# The solver comparisons of results/solver_comparison/ (issue 12): every installed solver on the AMIGO test batch and
# the fractional-order suite, min ISE s.t. Ms <= 1.4 and 2.0, PI and FO-PI, 400 evaluations per run (100 (n + 1)),
# 3 seeds of each stochastic solver on the FO suite, one (seed 0) on the AMIGO batch's 532 problems (the committed
# reports); many CPU-hours on 2 cores. Interrupted, the same command resumes.
COMPARE := compare-solvers --specifications ise-ms1.4,ise-ms2.0 --budget-evals 400 --jobs 2
compare: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/autotune $(COMPARE) --repeats 3 problems/suites/fractional.toml --out results/solver_comparison/fractional
	MPLBACKEND=Agg $(VENV)/bin/autotune $(COMPARE) --repeats 1 problems/suites/amigo.toml --out results/solver_comparison/amigo

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
