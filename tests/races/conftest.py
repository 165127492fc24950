"""Race-test fixtures (replay_dir, race_runner) from emu.testing."""

from emu.testing import race_runner, replay_dir  # noqa: F401 - pytest fixtures
