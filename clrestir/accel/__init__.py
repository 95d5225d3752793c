"""Acceleration structure: the host BVH2 build, its collapse into the BVH8 the render
passes traverse, and the device upload and trace helpers tests and benchmarks use.

    build.py     binned-SAH BVH2 (``build_bvh``), SAH cost
    collapse.py  BVH2 -> N-wide levels (greedy by area, small subtrees merged)
    bvh8.py      the 8-wide node records and Triangle4 leaf blocks
    device.py    ``DeviceBvh`` / ``DeviceBvh8`` and ``trace`` / ``occluded``

Traversal itself is OpenCL C: ``kernels/scene/bvh2.h`` (binary) and ``bvh8.h``, their
query interface in ``bvh.h``.
"""

from .build import MAX_SAH_DEPTH, Bvh, build_bvh, sah_cost
from .bvh8 import MERGE_LEAVES, Bvh8, build_bvh8, collapse8, leaf_blocks
from .device import TRACE_LOCAL_SIZE, DeviceBvh, DeviceBvh8, TraversalError, occluded, trace, triangles

__all__ = [
    "MAX_SAH_DEPTH", "MERGE_LEAVES", "TRACE_LOCAL_SIZE", "Bvh", "Bvh8", "DeviceBvh", "DeviceBvh8",
    "TraversalError", "build_bvh", "build_bvh8", "collapse8", "leaf_blocks", "occluded", "sah_cost",
    "trace", "triangles",
]
