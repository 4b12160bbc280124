# The two commands of the README:
#   make demo   - install into .venv, run the demo sweep on the synthetic tunnel, write the report
#                 and the robustness cards (OUT/report/index.html, OUT/cards/index.html)
#   make test   - install into .venv (with the test extra) and run the test suite
# and for maintainers:
#   make bench  - run every bench/bench_*.py; each rewrites its own section of bench/RESULTS.md
#                 (an hour or more on two cores: the estimator benches play 60 s episodes)
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= results/demo

$(VENV)/.installed: pyproject.toml setup.py
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

install: $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/vio-gym sweep scenarios/demo.yaml --out $(OUT)
	$(VENV)/bin/vio-gym report $(OUT)
	$(VENV)/bin/vio-gym card $(OUT)

test: $(VENV)/.installed
	$(PY) -m pytest -q -n 2

test-fast: $(VENV)/.installed
	$(PY) -m pytest -q -n 2 -m "not slow"

# one at a time: each bench times process CPU time and must not compete with another
BENCHES := geometry metrics wrappers env synthetic data frontend initialization msckf \
	sliding_window orbslam3 rolled openvins schurvins adapter_overhead occlusion sweep search testing gate sensitivity fuzz realtime adversary events paper
bench: $(VENV)/.installed
	@for b in $(BENCHES); do echo "== bench/bench_$$b.py"; $(PY) bench/bench_$$b.py || exit 1; done

.PHONY: install demo test test-fast bench
