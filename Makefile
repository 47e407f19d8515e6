# Two commands set up and run everything on a fresh clone (Python >= 3.10 with venv):
#   make demo   install, then calibrate the bundled PUMA 560 from its measurement file
#   make test   install, then run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow install clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[test,camera]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	mkdir -p build
	$(BIN)/urdfcal fit sample_robots/puma560.urdf sample_robots/puma560.csv \
		-o build/puma560_calibrated.urdf --report build/puma560_report.json \
		--plot build/puma560_fit.png --force

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist worksteal -m 'not slow'

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist worksteal -m slow

clean:
	rm -rf $(VENV) build
