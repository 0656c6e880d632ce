"""The rasterize driver streams a split's samples (two passes of its SampleSource), never holds them."""

from __future__ import annotations

import hashlib
import weakref

import numpy as np

from sdprep.core.samples import Sample, SampleDigest
from sdprep.datasets import get_adapter
from sdprep.raster import RasterConfig, rasterize
from sdprep.store import open_store


def test_digest_matches_the_samples_it_summarises(boston_world):
    samples = get_adapter("nuscenes").load_samples(boston_world.dataroot, "mini_train", "v1.0-mini", None, 1)
    digest = SampleDigest.of(iter(samples))  # a one-shot iterator is enough
    assert digest.n == len(samples)
    assert digest.first is not None and digest.first.token == samples[0].token
    assert digest.cities == tuple(sorted({s.city for s in samples}))
    assert digest.camera_channels == tuple(dict.fromkeys(c.channel for s in samples for c in s.cameras))
    expected = hashlib.sha256("\n".join(s.token for s in samples).encode()).hexdigest()
    assert digest.tokens_sha256 == expected
    assert SampleDigest.of([]) == SampleDigest(0, (), (), hashlib.sha256(b"").hexdigest(), None)


class CountingSource:
    """Wraps an adapter's source: counts passes and how many of its samples are alive at once."""

    def __init__(self, inner):
        self.inner, self.passes, self.alive, self.peak_alive = inner, 0, 0, 0

    def _gone(self):
        self.alive -= 1

    def __iter__(self):
        self.passes += 1
        for s in self.inner:
            proxy = TrackedSample(s.token, s.city, s.timestamp_us, s.pose, s.cameras)
            weakref.finalize(proxy, self._gone)  # samples are unhashable (arrays): count, not a WeakSet
            self.alive += 1
            self.peak_alive = max(self.peak_alive, self.alive)
            yield proxy


class TrackedSample(Sample):
    """A Sample that a weak reference can follow (Sample itself is slotted without __weakref__)."""

    __slots__ = ("__weakref__",)


def test_driver_streams_the_samples_and_writes_them_all(boston_world, boston_align, tmp_path, monkeypatch):
    adapter = get_adapter("nuscenes")
    samples = adapter.load_samples(boston_world.dataroot, "mini_train", "v1.0-mini", None, 1)
    sources = []
    real = adapter.sample_source

    def counting(*args, **kw):
        sources.append(CountingSource(real(*args, **kw)))
        return sources[-1]

    monkeypatch.setattr(type(adapter), "sample_source", lambda self, *a, **kw: counting(*a, **kw))
    monkeypatch.setattr(type(adapter), "load_samples", lambda *a, **kw: (_ for _ in ()).throw(AssertionError))
    monkeypatch.setattr("sdprep.store.zarr_store.FILL_SAMPLES", 4)  # runs of 4 samples
    monkeypatch.setattr("sdprep.store.zarr_store.TABLE_CHUNK", 4)  # in chunks of 4
    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=boston_world.dataroot,
        align_dir=boston_align,
        store=tmp_path / "s.zarr",
        version="v1.0-mini",
        split="mini_train",
        shard_size=4,
    )
    summary = rasterize(cfg)
    (src,) = sources
    assert src.passes == 2  # the digest, then the per-sample arrays
    # never more than a run of 4 and the run before it, and the digest's first sample
    assert len(samples) > 9 and src.peak_alive <= 9
    assert summary.n_samples == len(samples)
    root = open_store(cfg.store).root
    assert list(root["sample_token"][:]) == [s.token for s in samples]
    np.testing.assert_array_equal(root["pose"][:], np.array([s.pose for s in samples]))
    assert list(root["cam_path"][-1]) == [c.path for c in samples[-1].cameras]
