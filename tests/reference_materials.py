"""Plain Python / numpy versions of the material and text kernels that ``reference.py``
lacks: the box relabel of the voxeliser and the fixed-point text of the OBJ and pbrt
writers."""

import numpy as np


def relabel_boxes(image, los, size, src, dst):
    """A copy of ``image`` where each cube of ``size`` voxels from ``los[b]`` (clipped to
    the image) has its voxels labelled ``src`` set to ``dst``."""
    out = image.copy()
    for corner in np.asarray(los).reshape(-1, 3):
        box = tuple(slice(max(int(c), 0), max(int(c) + size, 0)) for c in corner)
        sub = out[box]
        sub[sub == src] = dst
    return out


def format_number(x: float, decimals: int) -> bytes:
    """One number as ``format_rows`` writes it: the integer ``int(|x| * 10**decimals +
    0.5)`` (float arithmetic) in units of the last decimal, a "-" where ``x < 0`` and that
    integer is not 0, trailing zeros and a bare point dropped."""
    x = float(x)
    scaled = int(abs(x) * 10.0**decimals + 0.5)
    ip, fp = divmod(scaled, 10**decimals)
    text = ("-" if x < 0 and scaled != 0 else "") + str(ip)
    if fp:
        text += "." + f"{fp:0{decimals}d}".rstrip("0")
    return text.encode()


def format_rows(values, literals, decimals) -> bytes:
    """``format_rows`` one number at a time."""
    values = np.asarray(values, np.float64)
    dec = np.broadcast_to(np.asarray(decimals, np.int64), (values.shape[1],))
    parts = []
    for row in values:
        for c, x in enumerate(row):
            parts += [literals[c], format_number(x, int(dec[c]))]
        parts.append(literals[-1])
    return b"".join(parts)
