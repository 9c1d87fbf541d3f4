"""pytest plugin for mutation runs: ``khepera.X`` is the mutated copy of ``X`` under ``mutants/``.

The package installs from root folders (``khepera.protocol = protocol`` ...), so
an import of ``khepera.services.driver`` would load the editable install's
original file, not mutmut's copy, and mutmut keys its mutants by the copy's
path (``services.driver``). This finder, first on ``sys.meta_path``, makes
``khepera.X.Y`` the very module object ``X.Y`` imported from the working
directory (mutants/), so tests exercise the mutants and every module exists
once. It also empties the codec's per-class caches before each test: mutmut
forks the mutant runs from a process that already ran the suite, so a cached
validator compiled from the original code would hide the mutant, and mutmut
must see every test that validates a message as a user of the compiler (it
runs against a mutant only the tests that called the mutated function).

Property tests run at most ``MAX_EXAMPLES`` derandomised examples per mutant:
the hand-written cases still run in full, and a mutant's verdict is the same
on every run (a full hypothesis budget per mutant made a run take hours).

``MUTATION_TESTS`` (test file paths, space-separated) keeps only those tests:
``tools/mutation.sh ci`` judges the safety-critical modules by their own unit
tests, so that the run fits in CI. ``MUTATION_SKIP`` (words) leaves out the tests whose id
contains one of them (e.g. a long learning run that would run against every mutant).

Used only by mutmut (``pytest_add_cli_args`` in pyproject.toml).
"""

from __future__ import annotations

import importlib
import os
import importlib.abc
import importlib.machinery
import sys
import types

PREFIX = "khepera"
MAX_EXAMPLES = 10


class _Existing(importlib.abc.Loader):
    def __init__(self, module: types.ModuleType):
        self.module = module

    def create_module(self, spec):
        return self.module

    def exec_module(self, module):
        pass


class _AliasFinder(importlib.abc.MetaPathFinder):
    """``khepera`` is an empty package; ``khepera.X.Y`` is the module ``X.Y``."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname == PREFIX:
            return importlib.machinery.ModuleSpec(fullname, None, is_package=True)
        if not fullname.startswith(PREFIX + "."):
            return None
        module = importlib.import_module(fullname[len(PREFIX) + 1:])
        return importlib.machinery.ModuleSpec(fullname, _Existing(module), is_package=hasattr(module, "__path__"))


def install() -> None:
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        stale = [name for name in sys.modules if name == PREFIX or name.startswith(PREFIX + ".")]
        for name in stale:  # loaded from the original sources before this plugin
            del sys.modules[name]
        sys.meta_path.insert(0, _AliasFinder())


install()


def pytest_collection_modifyitems(config, items):
    from hypothesis import settings

    keep = os.environ.get("MUTATION_TESTS", "").split()
    skip = os.environ.get("MUTATION_SKIP", "").split()
    if keep or skip:
        chosen = [i for i in items if (not keep or any(i.nodeid.startswith(k) for k in keep))
                  and not any(s in i.nodeid for s in skip)]
        config.hook.pytest_deselected(items=[i for i in items if i not in chosen])
        items[:] = chosen

    for item in items:
        test = getattr(item, "obj", None)
        old = getattr(test, "_hypothesis_internal_use_settings", None)
        if old is not None:
            test._hypothesis_internal_use_settings = settings(
                old, max_examples=min(old.max_examples, MAX_EXAMPLES), derandomize=True, database=None)


def pytest_runtest_setup(item):
    from khepera.protocol import compiled, fields

    compiled.compiled.cache_clear()
    fields.specs.cache_clear()
