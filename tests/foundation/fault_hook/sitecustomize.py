"""Loaded by Python at start-up when this folder is on PYTHONPATH (tests/foundation/faultfs.py):
``LAGMEMO_TEST_FAULT=<full|readonly>:<path>[:<path>...]`` makes every write under those paths fail."""

import os

_spec = os.environ.get("LAGMEMO_TEST_FAULT")
if _spec:
    import sys

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))))
    from tests.foundation.faultfs import ERRNO, fail_writes

    _fault, _, _paths = _spec.partition(":")
    fail_writes([p for p in _paths.split(os.pathsep) if p], ERRNO[_fault])
