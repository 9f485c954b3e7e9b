"""Shared test configuration.

- float64 is enabled for the whole suite (fits and finite differences need it); tests of float32
  behaviour ask for float32 arrays explicitly.
- one persistent JAX compilation cache for the run (a temporary folder, removed at the end),
  shared by pytest-xdist's workers and by the CLI, notebook and README subprocesses the tests
  start: most of the suite's time is compiling the fit programs, and without it every process
  compiles the same ones again. ``BRDF_FIT_CACHE_DIR`` points the CLI there too, so that no test
  writes to the user's own cache. The traced-program cache that the CLI run in-process turns on
  is off again after each test, so that the other tests share their programs through that cache.
- XLA's CPU backend compiles the suite's eager operations (thousands of small programs, one per
  operation, shape and dtype) through its LLVM IR emitters rather than its MLIR fusion emitters
  (``--xla_cpu_use_fusion_emitters=false`` in ``XLA_FLAGS``, unless the caller set the option): a
  third less time per compilation (a third of the suite's files: 193 against 218 s). The fit
  programs use these emitters anyway (:data:`brdf_fit._compiler.PROGRAM_OPTIONS`) and the
  posterior's log-probability asks for the fusion emitters by name, so both are compiled here as
  for users; the other jitted functions (lighting, export, reports) compile with the older
  emitters here, which the tests' tolerances do not tell apart.
- ``measured`` finds the measured data (``$BRDF_FIT_DATA``, else ``../shared/data/measured``
  beside the checkout). Where it is absent the tests that need it skip with
  a reason saying how to get it; ``BRDF_FIT_REQUIRE_DATA=1`` (set by ``.ci/run``) turns that skip
  into a failure, so CI never passes without them.
- ``BRDF_FIT_NO_SKIP=1`` (set by ``.ci/run``, which installs the ``[test]`` extra and every tool
  the tests use) turns every skip into a failure, so that a broken install fails CI instead of
  shrinking it; a test that may still skip there says why with
  ``@pytest.mark.may_skip(reason="...")``. Expected failures (``xfail``) are not skips.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

# before jax starts its backend, which reads the flags once (module docstring)
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=false".strip()

import jax
import pytest

jax.config.update("jax_enable_x64", True)

from data_loaders.paths import measured_data_dir, missing_data_hint  # noqa: E402

#: The project's data beside the checkout (``../shared/data/measured``), for runs that do not set
#: BRDF_FIT_DATA: the package reads only the variable, so it is set here, where the CLI, notebook
#: and README subprocesses the tests start inherit it too.
_CHECKOUT_DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "measured"
if not os.environ.get("BRDF_FIT_DATA") and _CHECKOUT_DATA.is_dir():
    os.environ["BRDF_FIT_DATA"] = str(_CHECKOUT_DATA)

_CACHE_KEY = "brdf_fit_test_cache"


def _use_cache(folder: str) -> None:
    jax_dir = os.path.join(folder, "jax")
    os.environ["BRDF_FIT_CACHE_DIR"] = jax_dir  # the CLI's own cache (brdf_fit.cli._fit)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = jax_dir  # subprocesses that do not run the CLI
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.05"
    jax.config.update("jax_compilation_cache_dir", jax_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.05)


#: Every skip fails, unless the test is marked ``may_skip`` with a reason (module docstring).
NO_SKIP = os.environ.get("BRDF_FIT_NO_SKIP") == "1"


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (path, line, "Skipped: reason")
        return f"{longrepr[0]}:{longrepr[1]}: {longrepr[2]}"
    return str(longrepr)


def _as_failure(report, what: str) -> None:
    reason = _skip_reason(report)
    report.outcome = "failed"
    report.longrepr = f"{what} skipped, and BRDF_FIT_NO_SKIP=1 forbids skips here: {reason}"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    report = yield
    if NO_SKIP and report.skipped and not hasattr(report, "wasxfail"):
        mark = item.get_closest_marker("may_skip")
        if mark is None or not str(mark.kwargs.get("reason", "")).strip():
            _as_failure(report, item.nodeid)
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    report = yield
    if NO_SKIP and report.skipped:  # a module-level skip (importorskip): no test to mark
        _as_failure(report, collector.nodeid)
    return report


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "may_skip(reason): the test may skip even under BRDF_FIT_NO_SKIP=1 (CI); the reason says why",
    )
    worker = getattr(config, "workerinput", None)
    if worker is not None:  # an xdist worker: the controller's folder
        _use_cache(worker[_CACHE_KEY])
        return
    folder = tempfile.mkdtemp(prefix="brdf-fit-tests-")
    config.stash[_STASH] = folder
    _use_cache(folder)
    if config.pluginmanager.hasplugin("xdist"):
        config.pluginmanager.register(_XdistCache(folder))


def pytest_unconfigure(config: pytest.Config) -> None:
    folder = config.stash.get(_STASH, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


_STASH = pytest.StashKey[str]()


class _XdistCache:
    """Hands the controller's cache folder to each xdist worker (a hook only xdist defines)."""

    def __init__(self, folder: str):
        self.folder = folder

    def pytest_configure_node(self, node) -> None:
        node.workerinput[_CACHE_KEY] = self.folder


@pytest.fixture(autouse=True)
def _program_cache_left_off():
    """The CLI run in-process turns the traced-program cache on for the rest of the process: off
    again after each test, so that the next tests run plain jit, whose programs JAX's compilation
    cache shares between the workers, as a library user's do (the program cache compiles its
    programs apart from that cache, so that they do not share them)."""
    yield
    program_cache = sys.modules.get("brdf_fit.fitting._program_cache")  # not imported: nothing on
    if program_cache is not None:
        program_cache.enable(None)


@pytest.fixture
def program_cache_off(monkeypatch):
    """The traced-program cache off during the test too: the CLI run in-process does not turn it
    on (``BRDF_FIT_CACHE_DIR=off``)."""
    monkeypatch.setenv("BRDF_FIT_CACHE_DIR", "off")


@pytest.fixture(scope="session")
def measured() -> Path:
    """Path of the shared measured-data folder (holding ``cornell-pcg/`` and others)."""
    d = measured_data_dir()
    if d is None:
        msg = f"measured BRDF data not found. {missing_data_hint()}"
        if os.environ.get("BRDF_FIT_REQUIRE_DATA") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return d


@pytest.fixture(scope="session")
def executed_notebooks(tmp_path_factory) -> Path:
    """A folder for the notebooks as tests/test_notebooks.py executed them (outputs included), from
    which the documentation test there builds the notebooks' pages without executing them again.
    Session-scoped, so per xdist worker: that file's tests run on one worker (``--dist loadfile``)."""
    return tmp_path_factory.mktemp("executed_notebooks")
