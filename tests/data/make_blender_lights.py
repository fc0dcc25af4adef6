"""Build tests/data/blender_lights.glb, a Blender scene with physically specified lights,
exported with Blender's own glTF exporter in its default "Standard" (physically based) lighting
mode, for tests/photometry.rs.

Run with Blender as a Python module (pip install bpy; Blender 5.0.1 was used, Python 3.11):

    python3.11 -m venv /work/venvs/bpy && /work/venvs/bpy/bin/pip install bpy
    cd tests/data && /work/venvs/bpy/bin/python make_blender_lights.py

The scene (Blender coordinates, Z up, metres; the exporter writes (x, y, z) as (x, z, -y)):
- Floor: 6 m x 6 m at z = 0, facing +z, base colour 0.5 (grey);
- Wall: x in [-3, 3], y = 3, z in [0, 3], facing -y, base colour (0.6, 0.5, 0.4);
- Card: x in [-1.6, -0.6], y = 1, z in [0, 0.9], facing -y, base colour (0.7, 0.2, 0.2);
- Bulb: point light, 1000 W, white, at (0, 0, 3);
- Sun: 3 W/m^2, white, pointing straight down (-z);
- Spot: 500 W, white, at (1.5, 0, 2) pointing straight down, spot_size 60 deg, blend 0.25
  (glTF outer cone 30 deg, inner 22.5 deg);
- Camera: 35 mm lens on a 36 mm sensor (sensor fit AUTO: horizontal), 320 x 240, at
  (0, -6, 2.5) looking at (0, 0, 0.5).

The exporter's Standard mode writes point/spot as W / (4 pi) * 683 cd and the sun as
W/m^2 * 683 lux (io_scene_gltf2/blender/exp/lights.py); the tests compute the expected
irradiance from the constants above, not from the file.
"""
import math
import os

import bpy
from mathutils import Vector

HERE = os.path.dirname(os.path.abspath(__file__))


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x = 320
    scene.render.resolution_y = 240
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = 1.0


def diffuse(name, rgb):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Metallic"].default_value = 0.0
    mat.use_backface_culling = False  # -> doubleSided: true
    return mat


def quad(name, corners, mat):
    """A quad from four corners, counter-clockwise seen from its front."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(corners, [], [(0, 1, 2, 3)])
    me.update()
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def light(name, kind, energy, location, **kw):
    data = bpy.data.lights.new(name, kind)
    data.energy = energy
    data.color = (1.0, 1.0, 1.0)
    for k, v in kw.items():
        setattr(data, k, v)
    ob = bpy.data.objects.new(name, data)
    ob.location = location
    ob.rotation_euler = (0.0, 0.0, 0.0)  # Blender lights shine along their local -z: down
    bpy.context.scene.collection.objects.link(ob)
    return ob


def main():
    reset()
    quad("Floor", [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], diffuse("Floor", (0.5, 0.5, 0.5)))
    quad("Wall", [(-3, 3, 0), (-3, 3, 3), (3, 3, 3), (3, 3, 0)], diffuse("Wall", (0.6, 0.5, 0.4)))
    quad("Card", [(-1.6, 1, 0), (-1.6, 1, 0.9), (-0.6, 1, 0.9), (-0.6, 1, 0)], diffuse("Card", (0.7, 0.2, 0.2)))

    light("Bulb", "POINT", 1000.0, (0.0, 0.0, 3.0))
    light("Sun", "SUN", 3.0, (0.0, 0.0, 5.0))
    light("Spot", "SPOT", 500.0, (1.5, 0.0, 2.0), spot_size=math.radians(60.0), spot_blend=0.25)

    cam = bpy.data.cameras.new("Camera")
    cam.lens = 35.0
    cam.sensor_width = 36.0
    cam.sensor_fit = "AUTO"
    ob = bpy.data.objects.new("Camera", cam)
    ob.location = (0.0, -6.0, 2.5)
    direction = Vector((0.0, 0.0, 0.5)) - ob.location
    ob.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.scene.camera = ob

    bpy.ops.export_scene.gltf(
        filepath=os.path.join(HERE, "blender_lights.glb"),
        export_format="GLB",
        export_cameras=True,
        export_lights=True,
        export_import_convert_lighting_mode="SPEC",  # the default, stated explicitly
        export_yup=True,
        export_apply=False,
    )


if __name__ == "__main__":
    main()
