# The two commands a newcomer needs:  make demo   and   make test
# Everything sets itself up first (tools/setup.sh is idempotent: seconds when nothing changed).
VENV ?= .venv
PY := $(VENV)/bin/python
export PYTHONUNBUFFERED = 1

.PHONY: setup test demo bench colcon clean

setup:
	@bash tools/setup.sh

# The whole suite, on two pytest-xdist workers (the tests wait on node processes about half
# their time: one worker leaves a core idle). Tests share the 2 cores between node processes:
# OpenMP threads must not busy-wait there. (Benchmarks keep the default policy: PASSIVE makes a
# 2-thread inference 4x slower.)
test: setup
	OMP_WAIT_POLICY=PASSIVE $(PY) -m pytest tests -n 2 --dist loadgroup --durations=15

demo: setup
	$(VENV)/bin/sculpt-demo $(DEMO_ARGS)

bench: setup
	$(VENV)/bin/sculpt-bench-codec
	$(VENV)/bin/sculpt-bench-fusion
	$(VENV)/bin/sculpt-bench-ingest
	$(VENV)/bin/sculpt-bench-policy
	$(VENV)/bin/sculpt-bench-clay

# Build the workspace with colcon into build/ install/ log/ (the layout `ros2 run` and
# `ros2 launch` use: config/, models/ and launch/ go to share/ of sculpt_msgs_py,
# sculpt_policy and sculpt_bringup).
colcon: setup
	. $(VENV)/bin/activate && AMENT_PREFIX_PATH=$$VIRTUAL_ENV CMAKE_PREFIX_PATH=$$VIRTUAL_ENV colcon build

clean:
	rm -rf build install log src/sculpt_msgs/build
