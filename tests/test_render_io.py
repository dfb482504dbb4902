"""Image and video output of the renderer (vipfluid.render.io); no Taichi needed."""
from __future__ import annotations

import numpy as np
import pytest


def _frames(n=5, h=90, w=161):
    y, x = np.mgrid[0:h, 0:w]
    return [np.stack([(x * 3 + k * 20) % 256, (y * 3) % 256, np.full_like(x, 128)], -1).astype(np.uint8)
            for k in range(n)]


def test_write_png_roundtrip(tmp_path):
    import imageio.v3 as iio
    from vipfluid.render.io import write_png

    img = _frames(1)[0]
    p = write_png(tmp_path / "sub" / "frame_00000.png", img)
    assert np.array_equal(iio.imread(p), img)
    assert [q.name for q in p.parent.iterdir()] == ["frame_00000.png"]      # no temp left


def test_video_writer_renames_on_close_and_drops_partial_on_error(tmp_path):
    from vipfluid.render.io import VideoWriter

    path = tmp_path / "video.mp4"
    with VideoWriter(path, fps=30) as vw:
        for f in _frames():
            vw.append(f)
        assert not path.exists()                  # still under the temporary name
    assert path.exists() and path.stat().st_size > 0
    assert sorted(q.name for q in tmp_path.iterdir()) == ["video.mp4"]
    import imageio.v2 as iio2
    with iio2.get_reader(path) as rd:             # readable, with every frame written
        assert rd.count_frames() == 5

    bad = tmp_path / "bad.mp4"
    with pytest.raises(RuntimeError), VideoWriter(bad, fps=30) as vw:
        vw.append(_frames(1)[0])
        raise RuntimeError("simulation crashed")
    assert not bad.exists()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["video.mp4"]


def test_video_writer_rejects_size_change(tmp_path):
    from vipfluid.render.io import VideoWriter

    with pytest.raises(ValueError, match="shape"), VideoWriter(tmp_path / "v.mp4") as vw:
        vw.append(np.zeros((90, 160, 3), np.uint8))
        vw.append(np.zeros((90, 162, 3), np.uint8))
    assert not (tmp_path / "v.mp4").exists()
