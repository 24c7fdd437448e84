"""Browser viewer of a scene's cached artifacts (viser): ``python -m pipeline view scene=demo``.

``app`` (the server and its scene / GUI), ``data`` (artifact resolution and reading),
``query`` (live queries through the ``localize`` stage's code), ``browser`` (headless
Chromium helpers for tests, screenshots and the benchmark). Importing this package
imports neither viser nor playwright.
"""
