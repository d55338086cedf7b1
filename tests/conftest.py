import pytest

from flexsim.spec import load_arm_spec


@pytest.fixture(scope="session")
def paper_spec():
    """Table I of the paper, as committed in models/two_link.toml."""
    return load_arm_spec()
