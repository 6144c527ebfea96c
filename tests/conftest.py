"""Test-suite settings.

Hypothesis runs derandomized by default, so a CI run is reproducible and cannot fail on an
example no earlier run saw; ``HYPOTHESIS_PROFILE=explore`` searches new random examples (and
any failure it finds should become a fixed case in the test it broke).
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
