"""pytest puts this folder on sys.path (so tests import flight_helpers). Every test under tests/e2e/ is marked
`e2e` (it starts processes, browsers or third-party clients), as are the few elsewhere that start a process."""

from pathlib import Path

import pytest

E2E = Path(__file__).parent / "e2e"


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        if E2E in item.path.parents:
            item.add_marker(pytest.mark.e2e)
