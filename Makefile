# Two commands do everything on a fresh machine:
#   make demo   — set up .venv and run the main job on the embedded default (the MuJoCo sim twin)
#   make test   — set up .venv and run the test suite (offline, hermetic)
.PHONY: setup demo test test-fast
setup:
	@scripts/bootstrap.sh
demo: setup
	@scripts/demo.sh $(ARGS)
test:
	@scripts/test.sh $(ARGS)
# the edit loop: the suite without the tests marked slow (CLI subprocesses, lerobot-train/-eval, sim rollouts)
test-fast:
	@scripts/test.sh -m "not slow" $(ARGS)
