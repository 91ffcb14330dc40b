import sys
from pathlib import Path

# The naive twins in tests/naive.py (and the helpers beside them) are imported by name.
sys.path.insert(0, str(Path(__file__).parent))

from hypothesis import settings  # noqa: E402
from hypothesis_profiles import PROFILE  # noqa: E402

# HYPOTHESIS_PROFILE=dev (the default, `make test`) or ci (CI): the default example count of a
# property test without its own, and no deadline (the machines are shared; a timing is not a
# property). Tests with their own count give it as hypothesis_profiles.examples(n).
settings.register_profile("dev", max_examples=20, deadline=None)
settings.register_profile("ci", max_examples=100, deadline=None, print_blob=True)
settings.load_profile(PROFILE)
