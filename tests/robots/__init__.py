"""Robot tests and their fakes, imported as ``tests.robots.*`` (the repository root is on the path)."""
