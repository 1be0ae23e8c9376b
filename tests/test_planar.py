"""PlanarRotations: the latest complete planar rotation, published whole, built on demand.
(It replaced points.LatestScan; these are that class's tests, on the one in use.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend import protocol as p
from backend.geometry import Mount
from backend.planar import PlanarRotations, rotation_points

MOUNT = Mount()


def chunk(distances, start_q6=-11520, step_q3=8):
    """Packed samples of a chunk: the given distances (mm) step_q3/8 degree apart."""
    offsets = np.arange(len(distances)) * step_q3
    return p.pack_samples(np.asarray(distances), offsets), start_q6


def test_a_rotation_is_read_only_and_whole():
    scans = PlanarRotations()
    assert scans.get() is None
    samples, start = chunk([1000, 0, 2000, 1500])
    assert scans.add(samples, start, (0.0, 0.0, 0.0), rotation=3, t=1.5, last=True, mount=MOUNT)
    scan = scans.get()
    assert scan.xyz.dtype == np.float32 and scan.xyz.shape == (3, 3)  # the no-return is dropped
    assert (scan.t, scan.rotation) == (1.5, 3)
    assert scans.get() is scan  # built once, then shared
    with pytest.raises(ValueError):
        scan.xyz[0, 0] = 2


def test_chunks_are_collected_per_rotation():
    scans = PlanarRotations()
    pose = (0.0, 0.0, 0.0)
    a, b, c, d = (
        chunk([1000 + 100 * i, 1000 + 100 * i], start_q6=-11520 + 2000 * i) for i in range(4)
    )
    assert not scans.add(*a, pose, rotation=7, t=1.0, last=False, mount=MOUNT)
    assert not scans.add(*b, pose, rotation=7, t=1.1, last=False, mount=MOUNT)
    assert scans.get() is None  # rotation 7 still being collected
    assert scans.add(*c, pose, rotation=8, t=1.2, last=False, mount=MOUNT)  # publishes 7
    scan = scans.get()
    assert scan.rotation == 7 and scan.t == 1.0
    np.testing.assert_array_equal(scan.xyz, rotation_points([(*a, pose), (*b, pose)], MOUNT))
    assert scans.add(*d, pose, rotation=8, t=1.3, last=True, mount=MOUNT)  # last: at once
    scan = scans.get()
    assert scan.rotation == 8 and len(scan.xyz) == 4
    scans.add(*a, pose, rotation=9, t=1.4, last=False, mount=MOUNT)
    scans.clear()  # forgets the published rotation and the one being collected
    assert scans.get() is None
    assert not scans.add(*b, pose, rotation=10, t=1.5, last=False, mount=MOUNT)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.integers(0, 16383), min_size=1, max_size=20),
            st.integers(-11520, 11000),
            st.sampled_from([(0.0, 0.0, 0.0), (1.0, -0.5, 0.3)]),
        ),
        min_size=1,
        max_size=5,
    )
)
def test_a_rotation_is_the_points_of_each_chunk_with_its_own_pose(parts):
    chunks = [(*chunk(d, start), pose) for d, start, pose in parts]
    whole = rotation_points(chunks, MOUNT)
    each = np.concatenate([rotation_points([c], MOUNT) for c in chunks])
    np.testing.assert_array_equal(whole, each)
