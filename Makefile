# make test: the CI suite (slow cases excluded, hypothesis "fast" profile: 30 examples a property);
# make nightly: every case, slow ones included (kill -9 faults, 1,000 examples a property).
test:
	python -m pytest -q
nightly:
	HYPOTHESIS_PROFILE=nightly python -m pytest -q -m "slow or not slow"
bench:
	python benchmarks/horizon_search.py
.PHONY: test nightly bench
