# Every target installs into .venv first, so a fresh clone needs nothing else.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

export OTPIPE_HOME ?= $(CURDIR)/.otpipe
export PREFECT_HOME ?= $(OTPIPE_HOME)/prefect
export PREFECT_SERVER_ANALYTICS_ENABLED := false


.PHONY: install demo test test-fast bench serve deploy worker ui clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	touch $(STAMP)

demo: install
	$(BIN)/otpipe run conf/quickstart.yaml

test: install  # the whole suite, on two workers (a module's tests stay on one: its fixtures are shared); the 20 slowest tests are listed
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=20

test-fast: install  # under 2 minutes: no servers, no long rollouts or trainings; then ruff
	$(BIN)/python -m pytest -q -m "not slow" -n 2
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: install
	$(BIN)/python -m benchmarks

serve: install  # a Prefect server (if none answers) serving the deployments; Ctrl-C stops both
	$(BIN)/python -m flows.serve

deploy: install  # prefect.yaml's deployments on the process work pool `otpipe-process` (then: make worker)
	$(BIN)/prefect work-pool inspect otpipe-process >/dev/null 2>&1 || $(BIN)/prefect work-pool create otpipe-process --type process
	OTPIPE_REPO=$(CURDIR) $(BIN)/prefect --no-prompt deploy --all

worker: install
	$(BIN)/prefect worker start --pool otpipe-process

ui: install
	$(BIN)/mlflow ui --host 127.0.0.1 --port 5000 --backend-store-uri sqlite:///$(OTPIPE_HOME)/mlflow.db \
		--default-artifact-root $(OTPIPE_HOME)/mlflow-artifacts

clean:
	rm -rf $(VENV) .otpipe
