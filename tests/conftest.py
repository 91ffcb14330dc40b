import sys
from pathlib import Path

# The naive twins in tests/naive.py are imported by name.
sys.path.insert(0, str(Path(__file__).parent))
