"""The fibers' viewer, shared by the studio's page and the notebook: ``static/viewer.js``
(three.js r170 vendored in ``static/vendor/``, so it works offline), the binary messages
it reads (``wire``), and its Jupyter widget (``widget``: ``fiberfill.view(agg)``, and an
Aggregate's own display in a notebook). The widget needs the ``notebook`` extra
(``pip install 'fiberfill[notebook]'``: anywidget, JupyterLab).
"""

from __future__ import annotations

from .assets import STATIC

__all__ = ["STATIC", "view"]


def view(aggregate, shape=None, *, height: int = 480, colour: str = "kind", ghost: bool = True):
    """Show ``aggregate`` inline in a Jupyter notebook, in the studio's three.js viewer.

    Parameters
    ----------
    aggregate : Aggregate
    shape : Shape, optional
        For the ghost and the depth colours; default: the one ``aggregate`` was filled
        in, rebuilt from its parameters (none when it cannot be).
    height : int
        Height of the view in pixels (160 to 2000).
    colour : {"kind", "depth", "misfit"}
        Colour by the fibers' kinds, their depth below the surface, or whether they fit.
    ghost : bool
        Show the shape as a translucent ghost.

    Returns
    -------
    widget.Viewer
        An anywidget: the last expression of a cell shows it. No server is started; the
        fibers go to the page through the notebook's own comm, as binary buffers.

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("blob"), 2048, rng=1)
    >>> ff.view(agg)  # doctest: +SKIP
    """
    from .widget import Viewer

    return Viewer(aggregate, shape, height=height, colour=colour, ghost=ghost)
