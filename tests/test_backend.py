"""Backend settings read from the environment (vipfluid.backend)."""
import pytest

from vipfluid import backend


def test_offline_cache_cap_from_the_environment(monkeypatch):
    monkeypatch.delenv("VIPFLUID_CACHE_MB", raising=False)
    assert backend.cache_limit_bytes() == backend.CACHE_MB * 1024 * 1024 > 100 * 1024 * 1024   # above Taichi's 100 MB
    monkeypatch.setenv("VIPFLUID_CACHE_MB", "256")
    assert backend.cache_limit_bytes() == 256 * 1024 * 1024
    for bad, msg in (("lots", "whole number of megabytes"), ("0", "at least 1 MB")):
        monkeypatch.setenv("VIPFLUID_CACHE_MB", bad)
        with pytest.raises(backend.BackendError, match=f"VIPFLUID_CACHE_MB: expected .*{msg}"):
            backend.cache_limit_bytes()


def test_the_runtime_uses_the_cap():
    import taichi as ti
    backend.init("cpu")
    assert ti.lang.impl.current_cfg().offline_cache_max_size_of_files == backend.cache_limit_bytes()
