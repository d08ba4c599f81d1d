import sys
from pathlib import Path

# make tests/reference.py importable as `reference` from every test folder
sys.path.insert(0, str(Path(__file__).parent))
