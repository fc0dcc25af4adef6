"""Independent numpy implementation of the glTF 2.0 metallic-roughness BRDF (glTF 2.0
specification, Appendix B "BRDF Implementation"), written from the spec's formulas, not from
src/material.rs, in float64:

    alpha = roughness^2
    D = alpha^2 chi+(N.H) / (pi ((N.H)^2 (alpha^2 - 1) + 1)^2)
    V = chi+(H.L) chi+(H.V) / ((|N.L| + sqrt(alpha^2 + (1 - alpha^2)(N.L)^2))
                              (|N.V| + sqrt(alpha^2 + (1 - alpha^2)(N.V)^2)))
    specular_brdf = V D
    diffuse_brdf = baseColor / pi
    metal_brdf = specular_brdf * (baseColor + (1 - baseColor)(1 - |V.H|)^5)     # conductor_fresnel
    dielectric_brdf = mix(diffuse_brdf, specular_brdf, 0.04 + 0.96 (1 - |V.H|)^5)  # fresnel_mix, ior 1.5
    f = mix(dielectric_brdf, metal_brdf, metallic)

Run as a script it writes tests/data/brdf/gltf_brdf_cases.json, the expected values of
tests/materials.rs (`brdf_matches_the_numpy_reference`, and the white-furnace albedos
`furnace` of `white_furnace_shows_the_spec_energy_loss`):

    python3 reference/gltf_brdf.py tests/data/brdf/gltf_brdf_cases.json
"""
import json
import sys

import numpy as np


def direction(theta_deg, phi_deg):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def gltf_brdf(base_color, metallic, roughness, l, v, n=np.array([0.0, 0.0, 1.0])):
    """f_r(l, v) per RGB channel; l, v unit vectors away from the surface."""
    c = np.asarray(base_color, dtype=np.float64)
    alpha = roughness * roughness
    h = (l + v) / np.linalg.norm(l + v)
    n_l, n_v, n_h = n @ l, n @ v, n @ h
    h_l, h_v = h @ l, h @ v
    if n_l <= 0 or n_v <= 0:
        return np.zeros(3)
    a2 = alpha * alpha
    d = a2 * (n_h > 0) / (np.pi * (n_h * n_h * (a2 - 1.0) + 1.0) ** 2)
    vis = (h_l > 0) * (h_v > 0) / ((abs(n_l) + np.sqrt(a2 + (1 - a2) * n_l * n_l)) * (abs(n_v) + np.sqrt(a2 + (1 - a2) * n_v * n_v)))
    spec = vis * d
    w = (1.0 - abs(h_v)) ** 5
    metal = spec * (c + (1.0 - c) * w)
    f_d = 0.04 + 0.96 * w
    dielectric = (1.0 - f_d) * c / np.pi + f_d * spec
    return (1.0 - metallic) * dielectric + metallic * metal


def directional_albedo(base_color, metallic, roughness, theta_o_deg, n_theta=3000, n_phi=1500):
    """E(v) = integral over the hemisphere of f_r(l, v) cos(theta_l) dl (white furnace value), by
    the midpoint rule in (theta, phi) (phi over [0, pi], doubled: the BRDF is symmetric about
    the plane of incidence). Vectorised restatement of gltf_brdf's formulas."""
    c = np.asarray(base_color, dtype=np.float64)[:, None, None]
    th = (np.arange(n_theta) + 0.5) / n_theta * (np.pi / 2)
    ph = (np.arange(n_phi) + 0.5) / n_phi * np.pi
    T, P = np.meshgrid(th, ph, indexing="ij")
    l = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)])
    v = direction(theta_o_deg, 0.0)[:, None, None]
    hs = l + v
    h = hs / np.linalg.norm(hs, axis=0)
    n_l, n_v, n_h = l[2], v[2], h[2]
    h_v = np.sum(h * v, axis=0)
    h_l = np.sum(h * l, axis=0)
    alpha = roughness * roughness
    a2 = alpha * alpha
    d = a2 * (n_h > 0) / (np.pi * (n_h * n_h * (a2 - 1.0) + 1.0) ** 2)
    vis = (h_l > 0) * (h_v > 0) / ((np.abs(n_l) + np.sqrt(a2 + (1 - a2) * n_l * n_l)) * (np.abs(n_v) + np.sqrt(a2 + (1 - a2) * n_v * n_v)))
    spec = vis * d
    w = (1.0 - np.abs(h_v)) ** 5
    metal = spec * (c + (1.0 - c) * w)
    f_d = 0.04 + 0.96 * w
    dielectric = (1.0 - f_d) * c / np.pi + f_d * spec
    f = (1.0 - metallic) * dielectric + metallic * metal
    dw = np.sin(T) * (np.pi / 2 / n_theta) * (np.pi / n_phi)
    return (2.0 * np.sum(f * n_l * dw, axis=(1, 2))).tolist()


def furnace_cases():
    out = []
    for metallic in [0.0, 1.0]:
        for roughness in [0.3, 0.6, 1.0]:
            for theta_o in [0.0, 45.0, 75.0]:
                out.append({"base_color": [1.0, 1.0, 1.0], "metallic": metallic, "roughness": roughness, "theta_o_deg": theta_o,
                            "albedo": directional_albedo([1.0, 1.0, 1.0], metallic, roughness, theta_o)})
    return out


def cases():
    out = []
    base = [0.9, 0.6, 0.2]
    for metallic in [0.0, 0.5, 1.0]:
        for roughness in [0.05, 0.2, 0.5, 1.0]:
            for theta_i in [0.0, 30.0, 60.0, 80.0]:
                for (theta_o, phi_o) in [(0.0, 0.0), (30.0, 180.0), (45.0, 90.0), (60.0, 180.0), (75.0, 0.0)]:
                    l = direction(theta_i, 0.0)
                    v = direction(theta_o, phi_o)
                    f = gltf_brdf(base, metallic, roughness, l, v)
                    out.append({"base_color": base, "metallic": metallic, "roughness": roughness,
                                "theta_i_deg": theta_i, "phi_i_deg": 0.0, "theta_o_deg": theta_o, "phi_o_deg": phi_o,
                                "f_r": f.tolist()})
    return out


if __name__ == "__main__":
    path = sys.argv[1] if len(sys.argv) > 1 else "tests/data/brdf/gltf_brdf_cases.json"
    doc = {"generator": "python3 reference/gltf_brdf.py " + path,
           "spec": "glTF 2.0 Appendix B (metallic-roughness BRDF), float64 numpy",
           "cases": cases(),
           "furnace": furnace_cases()}
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=1)
    print(f"wrote {len(doc['cases'])} cases to {path}")
    for c in doc["furnace"]:
        print(f"furnace metallic {c['metallic']} roughness {c['roughness']} theta_o {c['theta_o_deg']}: albedo {c['albedo'][0]:.4f}")
