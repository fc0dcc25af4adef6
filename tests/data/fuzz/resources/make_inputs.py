"""Inputs for the README's "Hostile inputs and limits" resource table (run in an empty directory,
then `bash measure.sh BASE_BINARY NEW_BINARY`): grid OBJs of 100 352 and 999 698 triangles,
quads at 500^2 and 2000^2 pixels, 20 000 coincident triangles, a 12000 x 12000 PNG (all black,
420 kB compressed), a 40000 x 40000 sensor and a sweep of 4294967295 frames."""
import struct, zlib

def grid(n, name):  # n x n quads = 2 n^2 triangles in a 100 mm square at z = -1000 mm
    with open(name, 'w') as f:
        s = 100.0 / n
        for j in range(n + 1):
            for i in range(n + 1):
                f.write(f"v {i*s-50:.5f} {j*s-50:.5f} -1000\n")
        w = n + 1
        for j in range(n):
            for i in range(n):
                a = j * w + i + 1
                f.write(f"f {a} {a+1} {a+w+1}\nf {a} {a+w+1} {a+w}\n")

BASE = '''[[light]]
type = "point"
position_mm = [0, 0, 0]
intensity = [1e6, 1e6, 1e6]
[camera.lens]
focal_length_mm = 50.0
f_number = 4.0
entrance_pupil_mm = 0.0
exit_pupil_mm = 0.0
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = PITCH
width_px = W
height_px = H
[render]
spp = 1
max_depth = 1
'''
QUAD = '[[quad]]\ncenter_mm = [0, 0, -1000]\nsize_mm = [400, 400]\nnormal = [0, 0, 1]\n'

def scene(w, h, pitch):
    return BASE.replace('PITCH', str(pitch)).replace('W', str(w)).replace('H', str(h))

grid(224, 'grid100k.obj')
grid(707, 'grid1m.obj')
for t in ['grid100k', 'grid1m']:
    open(f'{t}.toml', 'w').write(scene(64, 48, 0.5) + f'[[geometry]]\nfile = "{t}.obj"\n')
for n in [500, 2000]:
    open(f'px{n}.toml', 'w').write(scene(n, n, 16.0 / n) + QUAD)
with open('coinc.obj', 'w') as f:
    f.write("v -50 -50 -1000\nv 50 -50 -1000\nv 0 50 -1000\n" + "f 1 2 3\n" * 20000)
open('coinc.toml', 'w').write(scene(64, 48, 0.5) + '[[geometry]]\nfile = "coinc.obj"\n')

def chunk(t, d):
    return struct.pack('>I', len(d)) + t + d + struct.pack('>I', zlib.crc32(t + d) & 0xffffffff)
c = zlib.compressobj(9)
idat = b''.join(c.compress(b'\x00' + bytes(3 * 12000)) for _ in range(12000)) + c.flush()
open('huge12000.png', 'wb').write(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', 12000, 12000, 8, 2, 0, 0, 0))
                                  + chunk(b'IDAT', idat) + chunk(b'IEND', b''))
open('hugetex.toml', 'w').write(scene(64, 48, 0.5) + QUAD + 'texture = "huge12000.png"\n')
open('huge_sensor.toml', 'w').write(scene(40000, 40000, 0.5) + QUAD)
open('sweep.toml', 'w').write(scene(500, 500, 0.032) + QUAD
                              + '[sweep]\nkind = "lens_tilt"\naxis = "x"\nangles_deg = { from = -8.0, to = 8.0, count = 4294967295 }\n')
