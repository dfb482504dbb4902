"""scripts/eval_shift_check.py on a constructed evaluation group: the reference found among HiRes's
frames, the shifted frames and a method's image scored with the PSNR of their known errors."""
import importlib.util
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

pytestmark = pytest.mark.slow   # the eval's shift check: make test-all

spec = importlib.util.spec_from_file_location("eval_shift_check", Path(__file__).parents[1] / "scripts" / "eval_shift_check.py")
shift = importlib.util.module_from_spec(spec)
spec.loader.exec_module(shift)


def test_shift_check_scores_known_errors(tmp_path, capsys):
    rng = np.random.default_rng(0)
    ref = rng.integers(40, 200, size=(24, 32, 3)).astype(np.uint8)
    frames = np.stack([np.clip(ref.astype(int) + 2 * abs(k - 6), 0, 255).astype(np.uint8) for k in range(20)])
    cmp_dir, run_dir = tmp_path / "compare" / "s@100" / "seed0", tmp_path / "runs" / "s@100" / "seed0" / "hires"
    cmp_dir.mkdir(parents=True), run_dir.mkdir(parents=True)
    np.save(run_dir / "frames.npy", frames)                  # frame 7 (index 6) is the reference
    iio.imwrite(cmp_dir / "reference.png", ref)
    mask = np.zeros(ref.shape[:2], np.uint8)
    mask[:, :16] = 255
    iio.imwrite(cmp_dir / "mask-salient.png", mask)
    iio.imwrite(cmp_dir / "lores.png", (ref.astype(int) + 10).astype(np.uint8))
    assert shift.main([str(tmp_path), "s@100", "--methods", "lores,vip"]) == 0
    out = capsys.readouterr().out
    assert "the reference is HiRes's frame 7" in out
    for k in (2, 5, 10):                                     # error 2k grey levels in every channel
        assert f"{k:2d} frames later: {10 * np.log10(255 ** 2 / (2 * k) ** 2):6.2f} dB" in out
    assert f"sharp {10 * np.log10(255 ** 2 / 100):6.2f} dB" in out
    with pytest.raises(SystemExit):
        shift.main([str(tmp_path), "other@100"])
