"""``fiberfill studio`` stops cleanly: Ctrl-C or SIGTERM of the real server process, after
it has filled a mesh (libigl's trees alive), prints no leak report and no traceback."""

import json
import os
import re
import signal
import subprocess
import sys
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
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert "leaked" not in err and "Traceback" not in err, err
    assert err == said and proc.returncode == code, (proc.returncode, err)
    assert not list(tmp_path.glob("fiberfill-studio-*"))  # removed on the way out
