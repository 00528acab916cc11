"""``fiberfill studio``: design an aggregate live in the browser.

A Starlette/uvicorn server over the library (``server.py``) and a static three.js page
(``static/``, three.js vendored: it works offline). docs/studio.md says why not viser.
Needs the ``studio`` extra: ``pip install 'fiberfill[studio]'``.
"""

from __future__ import annotations

import ipaddress
import socket
import sys

from .._util import FiberfillError

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    """Register ``fiberfill studio`` on the CLI's subparsers."""
    p = subparsers.add_parser(
        "studio",
        help="design an aggregate live in the browser",
        description="Start a local server and open a page where every fill setting is a "
        "control: change one and the fibers refill and redraw. Ctrl-C stops it.",
    )
    p.add_argument(
        "shape", nargs="?", default="builtin:blob", help="what `fill` takes (default: the blob)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="port (8765; 0 picks a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.set_defaults(func=run)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def run(args) -> int:
    """Serve the studio until Ctrl-C."""
    try:
        import uvicorn

        from .server import Studio
    except ImportError as exc:
        raise FiberfillError(
            f"fiberfill studio needs {exc.name}; install it with pip install 'fiberfill[studio]'"
        ) from None
    from ..shapes import shape_from_spec

    if not 0 <= args.port <= 65535:
        raise FiberfillError(f"--port is {args.port}; it must be in 0..65535 (0: a free one)")
    shape_from_spec(args.shape)  # a bad SHAPE fails here, with fill's message
    family = socket.AF_INET6 if ":" in args.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((args.host, args.port))
    except OSError as exc:
        sock.close()
        raise FiberfillError(f"cannot listen on {args.host}:{args.port}: {exc.strerror}") from None
    sock.listen(64)
    port = sock.getsockname()[1]
    studio = Studio(args.shape)
    studio.set_address(args.host, port)
    shown = args.host if ":" not in args.host else f"[{args.host}]"
    url = f"http://{shown if not _is_loopback(args.host) else '127.0.0.1'}:{port}/"
    if not _is_loopback(args.host):
        print(
            f"warning: --host {args.host} lets other machines reach the studio; "
            "it checks Host and Origin but has no password",
            file=sys.stderr,
        )
    print(f"studio at {url}", flush=True)
    if not args.no_browser:
        import webbrowser

        webbrowser.open(url)
    # No permessage-deflate: compressing the fibers' float32 arrays cost more time (about
    # 150 ms for 2048 fibers) than sending them uncompressed over the loopback.
    config = uvicorn.Config(
        studio.app,
        log_level="warning",
        ws_max_size=1 << 20,
        ws_per_message_deflate=False,
        lifespan="off",
    )
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # uvicorn re-raises Ctrl-C once it has shut down cleanly
        pass
    finally:
        studio.close()
        sock.close()
    return 0
