"""The real ``fiberfill studio`` process: ``?wait=frame``'s image answered once the page
has drawn, and a clean stop: Ctrl-C or SIGTERM, after it has filled a mesh (libigl's
trees alive), prints no leak report and no traceback."""

import json
import os
import re
import signal
import subprocess
import sys
import urllib.error
import urllib.request

import pytest

pytest.importorskip("starlette", reason="the studio extra (starlette) is not installed")
from conftest import mesh_path  # noqa: E402

STOPS = [(signal.SIGINT, 0, ""), (signal.SIGTERM, 143, "fiberfill: terminated\n")]


@pytest.mark.parametrize(("sig", "code", "said"), STOPS)
def test_stopping_the_studio_prints_nothing_but_its_line(tmp_path, sig, code, said):
    mesh = mesh_path("stanford-bunny-closed-3k.off")
    # A fresh grid cache: the grid is built from the mesh's exact distance (libigl's trees).
    env = os.environ | {"TMPDIR": str(tmp_path), "FIBERFILL_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberfill.cli", "studio", str(mesh), "--port", "0",
         "--no-browser"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        m = re.fullmatch(r"studio at (http://(127\.0\.0\.1:\d+)/)\n", proc.stdout.readline())
        assert m, proc.stderr.read()
        url, host = m.groups()
        args = {"seed": 1, "count": 200, "scale_to": 50, "resolution": 48}
        body = {"settings": {"shape": "start", "args": args}, "format": ".npz"}
        request = urllib.request.Request(url + "api/export", data=json.dumps(body).encode(),
                                         headers={"Host": host})  # fmt: skip
        with urllib.request.urlopen(request, timeout=120) as r:
            assert r.status == 200 and len(r.read()) > 1000
        assert list(tmp_path.glob("fiberfill-studio-*"))  # its private folder, while it runs
        _frame_wait(url, host)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert "leaked" not in err and "Traceback" not in err, err
    assert err == said and proc.returncode == code, (proc.returncode, err)
    assert not list(tmp_path.glob("fiberfill-studio-*"))  # removed on the way out


def _frame_wait(url, host):
    """``?wait=frame``: the image waits for the page's word; a bad token is one line."""
    token = "ab" * 16
    drawn = urllib.request.Request(url + "api/frame-drawn", data=json.dumps({"token": token})
                                   .encode(), headers={"Host": host})  # fmt: skip
    with urllib.request.urlopen(drawn, timeout=10) as r:
        assert r.status == 204
    wait = urllib.request.Request(url + f"api/frame-wait?token={token}", headers={"Host": host})
    with urllib.request.urlopen(wait, timeout=10) as r:  # told already: at once
        assert r.headers["content-type"] == "image/gif" and r.read()[:6] == b"GIF89a"
    bad = urllib.request.Request(url + "api/frame-wait?token=../x", headers={"Host": host})
    try:
        urllib.request.urlopen(bad, timeout=10)
        raise AssertionError("a bad token was taken")
    except urllib.error.HTTPError as exc:
        assert exc.code == 400 and "is not 16 to 64 hex digits" in exc.read().decode()
