"""Synthetic overhead-camera frames for the vision tests, drawn independently of the pipeline: each pixel's
colour is the area-weighted mix of what covers it (sampled 8 x 8 per pixel, as a camera integrates light), discs
of mark colour on the red table, grey bars (an arm link passing above) over them."""

import numpy as np

TABLE_BGR = (26, 26, 178)
MARK_BGR = (26, 89, 13)
BAR_BGR = (200, 200, 200)
SUPERSAMPLE = 8


def draw_frame(marks=(), bars=(), width=640, height=480, background=TABLE_BGR, colour=MARK_BGR) -> np.ndarray:
    """BGR uint8 frame with discs ``marks`` = (u, v, radius_px) at sub-pixel centres (pixel centres at integers)
    and bars ``bars`` = (u0, v0, u1, v1, width_px) over them."""
    frame = np.empty((height, width, 3), float)
    frame[:] = background
    boxes = [(u - r - 2, v - r - 2, u + r + 2, v + r + 2) for u, v, r in marks]
    boxes += [(min(u0, u1) - w, min(v0, v1) - w, max(u0, u1) + w, max(v0, v1) + w) for u0, v0, u1, v1, w in bars]
    ss = SUPERSAMPLE
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    for a0, b0, a1, b1 in boxes:
        c0, c1 = max(int(np.floor(a0)), 0), min(int(np.ceil(a1)) + 1, width)
        r0, r1 = max(int(np.floor(b0)), 0), min(int(np.ceil(b1)) + 1, height)
        if c0 >= c1 or r0 >= r1:
            continue
        uf = (np.arange(c0, c1)[:, None] + offs[None, :]).ravel()
        vf = (np.arange(r0, r1)[:, None] + offs[None, :]).ravel()
        vv, uu = np.meshgrid(vf, uf, indexing="ij")
        in_mark = np.zeros(uu.shape, bool)
        for u, v, r in marks:
            in_mark |= (uu - u) ** 2 + (vv - v) ** 2 <= r * r
        in_bar = np.zeros(uu.shape, bool)
        for u0, v0, u1, v1, w in bars:
            d = np.array([u1 - u0, v1 - v0], float)
            d /= np.linalg.norm(d)
            in_bar |= np.abs((uu - u0) * d[1] - (vv - v0) * d[0]) <= w / 2
        in_mark &= ~in_bar
        shape = (r1 - r0, ss, c1 - c0, ss)
        cm = in_mark.reshape(shape).mean(axis=(1, 3))[..., None]
        cb = in_bar.reshape(shape).mean(axis=(1, 3))[..., None]
        frame[r0:r1, c0:c1] = (np.array(colour) * cm + np.array(BAR_BGR) * cb
                               + np.array(background) * (1 - cm - cb))
    return np.clip(np.rint(frame), 0, 255).astype(np.uint8)
