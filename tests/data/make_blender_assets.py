"""Build the small glTF/OBJ test assets of tests/loaders.rs with Blender's own exporters.

Run with Blender as a Python module (pip install bpy, Blender 5.0.1 was used):

    python3 -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy
    cd tests/data && /tmp/bpyenv/bin/python make_blender_assets.py

Every number the tests check is a constant of this script (vertex positions, transforms,
colours, light energies, the texture's texels), so the tests know the expected values without
trusting our loaders. Blender is Z-up; its glTF/OBJ exporters convert to Y-up:
(x, y, z)_blender -> (x, z, -y)_gltf. Lights are exported with lighting mode RAW, which writes
the Blender energy unchanged as the glTF intensity (W -> "cd"/"lux" number for number).
"""
import math
import os
import struct
import zlib

import bpy

HERE = os.path.dirname(os.path.abspath(__file__))
TEX_W, TEX_H = 8, 4


def texel(col, row):
    """The 8-bit sRGB texel at (col, row), row 0 = top row of the PNG (tests repeat this formula)."""
    return (16 + 32 * col, 40 + 60 * row, 10 + 20 * ((col + 2 * row) % 8))


def write_png(path):
    """A tiny RGB PNG written by hand (zlib + CRC), so its texels are exactly `texel`."""
    raw = b"".join(b"\x00" + bytes(c for x in range(TEX_W) for c in texel(x, y)) for y in range(TEX_H))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", TEX_W, TEX_H, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x = 640
    scene.render.resolution_y = 480
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = 1.0


def make_mesh(name, verts, faces, uvs=None, material=None, parent=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    if uvs is not None:
        layer = me.uv_layers.new(name="UVMap")
        for loop in me.loops:
            layer.data[loop.index].uv = uvs[loop.vertex_index]
    me.update()
    if material is not None:
        me.materials.append(material)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    if parent is not None:
        ob.parent = parent
    return ob


def principled(mat):
    mat.use_nodes = True
    return mat.node_tree.nodes["Principled BSDF"]


def checker_material(png_path, interpolation, extension):
    img = bpy.data.images.load(png_path)
    mat = bpy.data.materials.new("Checker")
    bsdf = principled(mat)
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = interpolation
    tex.extension = extension
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    mat.use_backface_culling = False  # -> doubleSided: true
    return mat


# The textured quad: 2 m x 1 m in Blender's XY plane, UV (0,0) at the lower left.
QUAD_VERTS = [(-1.0, -0.5, 0.0), (1.0, -0.5, 0.0), (1.0, 0.5, 0.0), (-1.0, 0.5, 0.0)]
QUAD_UVS = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]


def export_gltf(path, fmt):
    bpy.ops.export_scene.gltf(
        filepath=path,
        export_format=fmt,
        export_cameras=True,
        export_lights=True,
        export_import_convert_lighting_mode="RAW",
        export_yup=True,
        export_apply=False,
    )


def quad_textured():
    """quad_textured.gltf + .bin + checker.png: external buffer and texture, nearest + clamp."""
    reset()
    png = os.path.join(HERE, "checker.png")
    write_png(png)
    mat = checker_material(png, "Closest", "EXTEND")
    make_mesh("Quad", QUAD_VERTS, [(0, 1, 2, 3)], QUAD_UVS, mat)
    export_gltf(os.path.join(HERE, "quad_textured.gltf"), "GLTF_SEPARATE")


def scene_glb():
    """scene.glb: embedded texture, lights, emissive plane, camera, node hierarchy."""
    reset()
    png = os.path.join(HERE, "checker.png")
    mat = checker_material(png, "Linear", "REPEAT")
    make_mesh("Quad", QUAD_VERTS, [(0, 1, 2, 3)], QUAD_UVS, mat)

    # Emissive, single-sided plane: 1 m square at Blender z = 2, facing +z.
    emat = bpy.data.materials.new("Glow")
    b = principled(emat)
    b.inputs["Base Color"].default_value = (0.2, 0.3, 0.4, 1.0)
    b.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    b.inputs["Emission Strength"].default_value = 5.0
    emat.use_backface_culling = True  # -> doubleSided: false
    make_mesh("Glow", [(-0.5, -0.5, 2.0), (0.5, -0.5, 2.0), (0.5, 0.5, 2.0), (-0.5, 0.5, 2.0)],
              [(0, 1, 2, 3)], None, emat)

    # Node hierarchy: parent empty at (1, 2, 3), rotated 90 deg about z, uniform scale 2;
    # child triangle at local (1, 0, 0).
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location = (1.0, 2.0, 3.0)
    parent.rotation_euler = (0.0, 0.0, math.radians(90.0))
    parent.scale = (2.0, 2.0, 2.0)
    child = make_mesh("Child", [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.5, 0.0)], [(0, 1, 2)], parent=parent)
    child.location = (1.0, 0.0, 0.0)

    # Lights (RAW export: glTF intensity = Blender energy).
    point = bpy.data.lights.new("Point", "POINT")
    point.energy = 100.0
    point.color = (1.0, 0.5, 0.25)
    ob = bpy.data.objects.new("Point", point)
    ob.location = (1.0, -2.0, 3.0)
    bpy.context.scene.collection.objects.link(ob)

    spot = bpy.data.lights.new("Spot", "SPOT")
    spot.energy = 50.0
    spot.spot_size = math.radians(60.0)  # outer cone half-angle 30 deg
    spot.spot_blend = 0.25  # inner = 30 * 0.75 = 22.5 deg
    ob = bpy.data.objects.new("Spot", spot)
    ob.location = (0.0, 0.0, 4.0)
    ob.rotation_euler = (math.radians(30.0), 0.0, 0.0)  # -z turned towards +y
    bpy.context.scene.collection.objects.link(ob)

    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy = 3.0
    ob = bpy.data.objects.new("Sun", sun)
    ob.rotation_euler = (0.0, math.radians(45.0), 0.0)
    bpy.context.scene.collection.objects.link(ob)

    # Camera at (0, -5, 1) looking along +y (Blender) = -z (glTF); vertical fov 40 deg.
    cam = bpy.data.cameras.new("Cam")
    cam.sensor_fit = "VERTICAL"
    cam.sensor_height = 24.0
    cam.lens = 12.0 / math.tan(math.radians(20.0))
    ob = bpy.data.objects.new("Cam", cam)
    ob.location = (0.0, -5.0, 1.0)
    ob.rotation_euler = (math.radians(90.0), 0.0, 0.0)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.scene.camera = ob

    export_gltf(os.path.join(HERE, "scene.glb"), "GLB")


def quad_obj():
    """quad.obj + quad.mtl (+ checker.png): Blender's OBJ exporter, a quad face and an emissive one."""
    reset()
    png = os.path.join(HERE, "checker.png")
    mat = checker_material(png, "Linear", "REPEAT")
    make_mesh("Quad", QUAD_VERTS, [(0, 1, 2, 3)], QUAD_UVS, mat)
    emat = bpy.data.materials.new("Glow")
    b = principled(emat)
    b.inputs["Base Color"].default_value = (0.2, 0.3, 0.4, 1.0)
    b.inputs["Emission Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    b.inputs["Emission Strength"].default_value = 5.0
    make_mesh("Glow", [(-0.5, -0.5, 2.0), (0.5, -0.5, 2.0), (0.5, 0.5, 2.0), (-0.5, 0.5, 2.0)],
              [(0, 1, 2, 3)], None, emat)
    bpy.ops.wm.obj_export(
        filepath=os.path.join(HERE, "quad.obj"),
        export_materials=True,
        export_triangulated_mesh=False,
        path_mode="RELATIVE",
        forward_axis="NEGATIVE_Z",
        up_axis="Y",
    )


if __name__ == "__main__":
    quad_textured()
    scene_glb()
    quad_obj()
