"""Every Hypothesis test in the suite is derandomized (same examples every run, no example
database), so a test run is deterministic; ``BUGBOT_HYPOTHESIS_PROFILE=dev`` draws at random."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("bugbot-tests", derandomize=True, database=None, deadline=None)
settings.load_profile("dev" if os.environ.get("BUGBOT_HYPOTHESIS_PROFILE") == "dev"
                      else "bugbot-tests")
