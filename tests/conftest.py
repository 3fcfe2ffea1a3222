import os

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("AFOTIS_QUICK", "1")


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """toolchain tests: the C the package compiles or generates, as files (``toolchain_common.write_sources``)."""
    from toolchain_common import write_sources
    return write_sources(tmp_path_factory.mktemp("src"))
