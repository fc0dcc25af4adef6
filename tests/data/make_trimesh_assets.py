"""Build box.glb and points.glb with trimesh's GLB exporter (trimesh 5.2.5 was used).

    /tmp/bpyenv/bin/pip install trimesh && cd tests/data && /tmp/bpyenv/bin/python make_trimesh_assets.py

box.glb: an axis-aligned box with extents (1, 2, 3) m centred at the origin (12 triangles,
corners at (+-0.5, +-1, +-1.5)). points.glb: a 3-point point cloud (a POINTS primitive, which
tiltlens must reject with an error naming the mesh).
"""
import os

import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))

box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
box.export(os.path.join(HERE, "box.glb"))

cloud = trimesh.PointCloud(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
cloud.export(os.path.join(HERE, "points.glb"))
