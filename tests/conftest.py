import pytest

import robots


@pytest.fixture(scope="session")
def cassie():
    """The nominal Cassie model (generated once per session, cached on disk)."""
    return robots.load("cassie")
