"""Where the viewer's page files are: ``static/`` (viewer.js, notebook.js, three.js)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["STATIC"]

#: viewer.js, notebook.js and three.js r170 (``vendor/``): what the studio serves under
#: /viewer/ and the notebook widget sends over its comm.
STATIC = Path(__file__).parent / "static"
