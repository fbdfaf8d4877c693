# make test: the CI suite (slow cases excluded); make nightly: the slow cases too.
test:
	python -m pytest -q
nightly:
	python -m pytest -q -m "slow or not slow"
bench:
	python benchmarks/horizon_search.py
.PHONY: test nightly bench
