# make test: the fast tier, the README's command (no subprocesses, CLI, docs site, peers or slow
# cases; hypothesis "fast" profile: 30 examples a property);
# make ci: fast + integration, what .ci/run runs after installing the extras (slow cases excluded);
# make nightly: every case, slow ones included (kill -9 faults, 1,000 examples a property).
test:
	python -m pytest -q
ci:
	python -m pytest -q -m "not slow" --durations=25
nightly:
	HYPOTHESIS_PROFILE=nightly python -m pytest -q -m "slow or not slow"
bench:
	python benchmarks/horizon_search.py
.PHONY: test ci nightly bench
