# Two commands do all the set-up (see README):
#   make train   create .venv, install hetmarl (CPU PyTorch), train HetGPPO on give_way_paper (Scenario B)
#                until it is solved (success >= 0.9 in 3 iterations in a row), at most 150 iterations
#   make test    create .venv, install hetmarl + test tools, run ruff, the type check (mypy) and the test suite
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

$(BIN)/hetmarl: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet -e ".[test]"
	touch $@

.PHONY: install train test bench
install: $(BIN)/hetmarl

train: install
	$(BIN)/hetmarl train give_way_paper --model hetgppo --set train.stop_at_success=0.9

test: install
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/pytest -q

bench: install
	$(BIN)/python benchmarks/bench_speed.py
	$(BIN)/python benchmarks/bench_learning.py
