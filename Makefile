# Two commands do everything on a fresh machine:
#   make demo   — set up .venv and run the main job on the embedded default (the MuJoCo sim twin)
#   make test   — set up .venv and run the test suite (offline, hermetic)
.PHONY: setup demo test
setup:
	@scripts/bootstrap.sh
demo: setup
	@scripts/demo.sh $(ARGS)
test:
	@scripts/test.sh $(ARGS)
