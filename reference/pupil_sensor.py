"""Mitsuba 3 sensor plugin ``tiltlens_pupil``: the pupil camera of Sinharoy, Rangarajan and
Christensen (Applied Optics 56(9) D37, 2017), written from the paper's equations, independently
of tiltlens (nothing here calls or ports tiltlens code).

Model (frames and signs as in shared/CONVENTIONS.md):

- The sensor-local frame of this plugin *is* the camera frame {C}: origin at the lens pivot, the
  scene at z < 0, +x right, +y up. ``to_world`` is tiltlens's ``world_from_camera``.
- The lens rotates about the pivot: ``R_l`` (columns = lens axes in {C}); entrance and exit pupil
  centres E = d_e r3, Ê = d̂_e r3 (r3 = R_l ẑ); exit-pupil radius a = m_p h_e / 2.
- The sensor pivot is t_i = (0, 0, ẑ_o), its axes the first two columns of ``R_i``.
- Pixels: film sample s in [0,1]² ((0,0) top-left) → column W s_x, row H s_y →
  x_I = (W/2 − col) p, y_I = (row − H/2) p (upright image: column grows with −x_I).
- A sample picks x̂ on the sensor and ê = Ê + R_l (a ρ̂) on the exit pupil (ρ̂ on the unit disk,
  concentric map). The conjugate entrance-pupil point is e = E + R_l (a ρ̂ / m_p).
- Object-space ray: in lens coordinates (p = x − E, q = x̂ − Ê) the ideal pupil lens maps
  q = f m_p M_p p / (m_p p_z + f) with M_p = diag(1, 1, m_p) (pupil lens formula, Eq. 13, with the
  chief-ray transfer of Eq. 7). Substituting the image ray q = m_p ρ + t l̂ (ρ = a ρ̂ / m_p) into
  the inverse map and taking the direction of the object-space line through e gives, for every t,
      l ∝ (f l̂_x + l̂_z ρ_x,  f l̂_y + l̂_z ρ_y,  f l̂_z / m_p),
  i.e. the ray is *bent at the aperture point*: no conjugate point is formed, so sensors inside the
  rear focal length (conjugates "beyond infinity") need no special case. The camera ray leaves e
  opposite to the light's travel, i.e. with a negative component along r3.
- Radiometry ``irradiance``: weight = (a² + û²) cosθ_s cosθ_p / r² with r = |x̂ − ê|,
  cosθ_s = |n_i · (x̂ − ê)|/r, cosθ_p = r3 · (x̂ − ê)/r (zero weight when ≤ 0), û = ẑ_o − d̂_e: the
  uniform-pupil-sample estimate of E = ∫ L cosθ_s cosθ_p / r² dA normalised so that a uniform
  unit-radiance scene gives 1 at the centre of an untilted lens. ``radiance``: weight 1.

Properties: focal_length_mm, pupil_magnification, entrance_pupil_mm, exit_pupil_mm,
entrance_pupil_diameter_mm, lens_rotation and sensor_rotation (strings of 9 numbers, row-major),
sensor_distance_mm, pixel_pitch_mm, radiometry ('irradiance' | 'radiance'), to_world, film, sampler.
Vectorised Dr.Jit code: in ``llvm_ad_rgb`` it is traced into the render kernel.
"""

import drjit as dr
import mitsuba as mi
import numpy as np


def _rows9(props, key):
    if not props.has_property(key):
        return np.eye(3)
    vals = [float(v) for v in str(props[key]).replace(",", " ").split()]
    if len(vals) != 9:
        raise ValueError(f"tiltlens_pupil: `{key}` needs 9 numbers (row-major 3x3), got {len(vals)}")
    m = np.array(vals, dtype=np.float64).reshape(3, 3)
    if np.abs(m.T @ m - np.eye(3)).max() > 1e-9 or np.linalg.det(m) < 0:
        raise ValueError(f"tiltlens_pupil: `{key}` is not a rotation: {m.tolist()}")
    return m


def rows_string(m):
    """A 3x3 matrix (rows) as the property string this plugin reads."""
    return " ".join(repr(float(v)) for v in np.asarray(m, dtype=np.float64).reshape(9))


_CLASSES = {}


def sensor_class():
    """The plugin class for the current variant (mi.Sensor differs per variant, so the class is
    defined after mi.set_variant)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("pupil_sensor: call mitsuba.set_variant(...) first")
    if variant in _CLASSES:
        return _CLASSES[variant]

    class PupilSensor(mi.Sensor):
        def __init__(self, props):
            super().__init__(props)
            self.m_needs_sample_3 = True
            self.f = float(props.get("focal_length_mm", 50.0))
            self.mp = float(props.get("pupil_magnification", 1.0))
            self.de = float(props.get("entrance_pupil_mm", 0.0))
            self.dhe = float(props.get("exit_pupil_mm", 0.0))
            self.he = float(props.get("entrance_pupil_diameter_mm", 0.0))
            self.zo = float(props.get("sensor_distance_mm", 50.0))
            self.pitch = float(props.get("pixel_pitch_mm", 0.01))
            self.radiometry = str(props.get("radiometry", "irradiance"))
            if self.radiometry not in ("irradiance", "radiance"):
                raise ValueError(f"tiltlens_pupil: radiometry must be 'irradiance' or 'radiance', got {self.radiometry!r}")
            if not (self.f != 0 and self.mp > 0 and self.he >= 0 and self.pitch > 0):
                raise ValueError("tiltlens_pupil: need focal_length_mm != 0, pupil_magnification > 0, "
                                 "entrance_pupil_diameter_mm >= 0, pixel_pitch_mm > 0")
            self.Rl = _rows9(props, "lens_rotation")
            self.Ri = _rows9(props, "sensor_rotation")
            size = self.film().size()
            crop = self.film().crop_size()
            if int(crop[0]) != int(size[0]) or int(crop[1]) != int(size[1]):
                raise ValueError("tiltlens_pupil: film crop windows are not supported")
            self.W, self.H = int(size[0]), int(size[1])
            self.a = 0.5 * self.mp * self.he
            uh = self.zo - self.dhe
            if uh == 0:
                raise ValueError("tiltlens_pupil: sensor pivot lies on the exit pupil")
            self.norm = self.a * self.a + uh * uh

        # Helpers: numpy constants as Dr.Jit vectors of the current variant.
        @staticmethod
        def _v(x):
            return mi.Vector3f(float(x[0]), float(x[1]), float(x[2]))

        def ray_in_camera(self, pos, ap):
            """{C}-space camera ray for film samples ``pos`` and aperture samples ``ap`` (Point2f).
            Returns (origin, unit direction, weight, valid)."""
            r1, r2, r3 = (self._v(self.Rl[:, k]) for k in range(3))
            i1, i2, n_i = (self._v(self.Ri[:, k]) for k in range(3))
            t_i = mi.Vector3f(0.0, 0.0, self.zo)
            # Sensor point.
            x_i = (0.5 * self.W - pos.x * self.W) * self.pitch
            y_i = (pos.y * self.H - 0.5 * self.H) * self.pitch
            xh = t_i + i1 * x_i + i2 * y_i
            # Exit-pupil point and its conjugate on the entrance pupil.
            disk = mi.warp.square_to_uniform_disk_concentric(ap)
            rho_x = disk.x * (self.a / self.mp)
            rho_y = disk.y * (self.a / self.mp)
            eh = r3 * self.dhe + (r1 * disk.x + r2 * disk.y) * self.a
            e = r3 * self.de + r1 * rho_x + r2 * rho_y
            # Image-side ray (towards the sensor), in lens coordinates.
            v = xh - eh
            lx, ly, lz = dr.dot(v, r1), dr.dot(v, r2), dr.dot(v, r3)
            # Object-side line direction (light travel when f l̂_z > 0), then into the scene.
            ox = self.f * lx + lz * rho_x
            oy = self.f * ly + lz * rho_y
            oz = self.f * lz / self.mp
            d = r1 * ox + r2 * oy + r3 * oz
            d = dr.select(oz > 0, -d, d)
            dn = dr.norm(d)
            valid = dn > 0
            d = d / dr.select(valid, dn, 1.0)
            if self.radiometry == "radiance":
                w = dr.select(valid, 1.0, 0.0)
            else:
                r2_ = dr.squared_norm(v)
                rr = dr.sqrt(r2_)
                cos_s = dr.abs(dr.dot(v, n_i)) / rr
                cos_p = lz / rr
                valid = valid & (cos_p > 0) & (r2_ > 0)
                w = dr.select(valid, self.norm * cos_s * cos_p / r2_, 0.0)
            return e, d, w, valid

        def sample_ray(self, time, sample1, sample2, sample3, active=True):
            e, d, w, valid = self.ray_in_camera(sample2, sample3)
            to_world = self.m_to_world.value() if hasattr(self.m_to_world, "value") else self.m_to_world
            o = to_world @ mi.Point3f(e)
            dw = dr.normalize(to_world @ mi.Vector3f(d))
            ray = mi.Ray3f(o, dw)
            ray.time = time
            return ray, mi.Spectrum(w)

        def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
            ray, w = self.sample_ray(time, sample1, sample2, sample3, active)
            rd = mi.RayDifferential3f(ray)
            rd.has_differentials = False
            return rd, w

        def to_string(self):
            return (f"TiltlensPupilSensor[f={self.f}, m_p={self.mp}, d_e={self.de}, d̂_e={self.dhe}, "
                    f"h_e={self.he}, z_o={self.zo}, {self.W}x{self.H} @ {self.pitch} mm, {self.radiometry}]")

    _CLASSES[variant] = PupilSensor
    return PupilSensor


def register():
    """Register ``tiltlens_pupil`` for the current variant (call after mi.set_variant)."""
    cls = sensor_class()
    mi.register_sensor("tiltlens_pupil", lambda props: cls(props))


def sensor_dict(cam, film, sampler, override=None):
    """A Mitsuba dict for ``tiltlens_pupil`` from an export's ``camera`` object."""
    c = dict(cam)
    if override:
        c.update(override)
    return {
        "type": "tiltlens_pupil",
        "focal_length_mm": float(c["focal_length_mm"]),
        "pupil_magnification": float(c["pupil_magnification"]),
        "entrance_pupil_mm": float(c["entrance_pupil_mm"]),
        "exit_pupil_mm": float(c["exit_pupil_mm"]),
        "entrance_pupil_diameter_mm": float(c["entrance_pupil_diameter_mm"]),
        "lens_rotation": rows_string(c["lens_rotation"]),
        "sensor_distance_mm": float(c["sensor_distance_mm"]),
        "sensor_rotation": rows_string(c["sensor_rotation"]),
        "pixel_pitch_mm": float(c["pixel_pitch_mm"]),
        "radiometry": str(c["radiometry"]),
        "to_world": mi.ScalarTransform4f(np.asarray(c["world_from_camera"], dtype=np.float64).tolist()),
        "film": film,
        "sampler": sampler,
    }
