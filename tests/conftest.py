import logging
import sys
from pathlib import Path

import pytest

# make tests/reference.py importable as `reference` from every test folder
sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(autouse=True)
def _restore_logging():
    """A test that runs the command line sets the root logger's level and handler (``--quiet``
    sets ERROR): put them back, so a later test's warnings reach ``caplog`` whatever the order."""
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    root.setLevel(level)
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
