# tplat: the two commands of the README. Both bootstrap first (idempotent).
.PHONY: demo demo-control test bootstrap lint pytest bench bags calibration soak clean

VENV := .venv
PY := $(VENV)/bin/python

bootstrap:
	@bash scripts/bootstrap.sh

demo: bootstrap
	$(VENV)/bin/tplat demo

# the closed loop live: track_steps on the EKF pose (controller node), its figures and plot
demo-control: bootstrap
	$(VENV)/bin/tplat demo --control

test: bootstrap lint pytest

lint:
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check --quiet src tests benchmarks scripts || { echo "ruff format: run '$(VENV)/bin/ruff format src tests benchmarks scripts'"; exit 1; }

# The core tests on every core (pytest-xdist, at most 4 workers), then the live rclpy tests alone:
# they run real nodes against wall-clock deadlines, and a loaded host is what they must not measure.
pytest:
	$(PY) -m pytest -n auto --maxprocesses 4 --ignore=tests/ros --durations=15
	$(PY) -m pytest tests/ros --durations=10

bench: bootstrap
	$(PY) benchmarks/bench_models.py
	$(PY) benchmarks/bench_plant.py
	$(PY) benchmarks/bench_rls.py
	$(PY) benchmarks/bench_ekf.py
	$(PY) benchmarks/bench_replay.py
	$(PY) benchmarks/bench_node_spin.py

bags: bootstrap
	bash scripts/make_reference_bags.sh

# the bags, then both reference calibrations refitted (realistic on bags/sine, ideal on the ideal rig's sine)
calibration: bootstrap
	bash scripts/make_reference_bags.sh --calibrate

# 10 min of the live chain (hardware + sensing) in real time against the issue's targets (not part of make test)
soak: bootstrap
	$(VENV)/bin/tplat soak --duration 600

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log ros2_ws/log-colcon.txt
