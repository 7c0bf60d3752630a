"""The ground-station tests' shared fixture: the app and an in-process SITL of two vehicles, 2 s flown."""

import pytest
from test_app_panels import Harness


@pytest.fixture
def gs(tmp_path):
    h = Harness(tmp_path)
    h.run(2.0)
    yield h
    h.close()
