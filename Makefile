# One entry point for the workflow. The README's two commands are `make run` and `make test`.
.PHONY: setup build run test bench clean help

help:
	@echo "make run    - the main job (sets itself up; see README)"
	@echo "make test   - colcon test over every package (sets itself up)"
	@echo "make setup  - venv + pinned wheels + colcon build (idempotent)"
	@echo "make bench  - benchmark scripts (figures in docs/benchmarks.md)"

setup build:
	./scripts/setup.sh

run:
	./scripts/main_job.sh $(ARGS)

test:
	./scripts/test.sh

bench: setup
	./scripts/bench.sh

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log
