# Two commands get a newcomer everything:  `make demo`  and  `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup bytecode demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

# the nodes' cached bytecode, as pip writes it for an installed copy: where PYTHONDONTWRITEBYTECODE
# is set, every node the suite or a run spawns would compile its ~55 modules again (~0.1 s)
bytecode: $(STAMP)
	$(BIN)/python tools/warm_bytecode.py

demo: bytecode  ## set up, then run scenario s1 on the embedded bus (results in out/s1)
	$(BIN)/lcacc run s1 --out out/s1

test: bytecode  ## set up, then lint, type-check and run the whole suite (SocketCAN part on a real vcan0)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -p no:cacheprovider --ignore=tests/vcan -m "not serial" -n 2 --dist loadfile
	$(BIN)/python -m pytest -q -p no:cacheprovider --ignore=tests/vcan -m serial
	@# mypy beside the SocketCAN suite: its User-Mode Linux guest keeps one core, mypy takes the other
	$(BIN)/mypy > $(VENV)/mypy.log 2>&1 & typing=$$!; \
	tools/vcan-run $(BIN)/python -m pytest -q -p no:cacheprovider --color=no tests/vcan; vcan=$$?; \
	wait $$typing; typed=$$?; echo "mypy:"; cat $(VENV)/mypy.log; \
	test $$vcan -eq 0 && test $$typed -eq 0

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: bytecode  ## the benchmarks whose figures the README reports
	$(BIN)/lcacc bench --solver osqp
	$(BIN)/lcacc bench --solver daqp
	$(BIN)/lcacc bench-can

clean:
	rm -rf $(VENV) out
