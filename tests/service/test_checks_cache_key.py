"""Issue 15: results the service cached before a change of the checks' rules are not served as current.

The service looks a finished job up by (kind, cache key, code version); the code version carries
``simulator.checks.CHECKS_VERSION``, so a job stored under an older checks version (or under the bare package
version, as before) is not found, and the scene runs again.
"""

from service.routes.jobs import code_version
from simulator.api import package_version
from simulator.checks import CHECKS_VERSION


def test_code_version_carries_the_checks_version():
    v = code_version()
    assert v == f"{package_version()}+checks{CHECKS_VERSION}"
    assert v != package_version()  # what jobs stored before this change carry
    assert len(v) <= 64  # the jobs table's column
