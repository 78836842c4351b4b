"""The documentation site builds with ``mkdocs build --strict``: a warning (a broken link or anchor, a
page missing from the nav, a docstring griffe cannot parse) fails the test.

Skipped unless the ``docs`` extra is installed (``make docs`` and ``make test`` install it).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    any(importlib.util.find_spec(name) is None
        for name in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers", "mkdocs_include_markdown_plugin")),
    reason="the docs extra is not installed (pip install -e '.[docs]')",
)


def test_site_builds_strict(tmp_path):
    site = tmp_path / "site"
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(ROOT / "mkdocs.yml"),
         "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    assert not re.search(r"^(WARNING|ERROR)\b", log, re.MULTILINE), log

    # the home page is the README, its relative image rewritten to resolve inside the site
    home = (site / "index.html").read_text(encoding="utf-8")
    assert "Quick start" in home
    images = re.findall(r'<img[^>]*\bsrc="([^"]+)"', home)
    assert images
    for src in images:
        assert (site / src).is_file(), src

    # the env page is FormationEnv's class docstring, with its sections
    env_page = (site / "env" / "index.html").read_text(encoding="utf-8")
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Episode End"):
        assert f">{section}<" in env_page, section
