"""Write the hard-case assets under reference_scenes/ (run from the repository root): the
broken patch below, the uv-degenerate quad and two normal maps (see their functions).

meshes/degenerate_patch.obj: a curved 6 x 6 patch over [-1, 1]^2 (object space, +Y up) whose
vertex data is broken on purpose, each defect at a known place (docs/numerical-notes.md):
- a vertex normal 5 units long and one 1e-3 long (unnormalized: normalized on load);
- a vertex normal of zero length (the interpolated normal then comes from the other corners);
- a vertex normal reversed (the interpolated normal passes through zero inside its triangles);
- one grid cell whose two triangles have zero normals at all three corners (n = 0: black);
- degenerate faces: a repeated index, three collinear vertices, and a sliver 1e-7 wide.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

N = 6  # grid vertices per side


def height(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    return 0.2 * (1 - x**2) * (1 - z**2)


def normal(x: float, z: float) -> np.ndarray:
    dx = 0.2 * (-2 * x) * (1 - z**2)
    dz = 0.2 * (1 - x**2) * (-2 * z)
    n = np.array([-dx, 1.0, -dz])
    return n / np.linalg.norm(n)


def main() -> None:
    out = Path("reference_scenes/meshes/degenerate_patch.obj")
    coords = np.linspace(-1.0, 1.0, N)
    v, vt, vn, faces = [], [], [], []
    index = {}
    for j, z in enumerate(coords):
        for i, x in enumerate(coords):
            index[i, j] = len(v)
            v.append((x, float(height(np.array(x), np.array(z))), z))
            vt.append(((x + 1) / 2, 1 - (z + 1) / 2))
            n = normal(x, z)
            if (i, j) == (1, 1):
                n = 5.0 * n  # long
            elif (i, j) == (1, 4):
                n = 1e-3 * n  # short
            elif (i, j) == (4, 1):
                n = 0.0 * n  # zero
            elif (i, j) == (4, 4):
                n = -n  # reversed
            vn.append(tuple(n))
    zero_cell = (2, 2)
    for j in range(N - 1):
        for i in range(N - 1):
            a, b, c, d = index[i, j], index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]
            if (i, j) == zero_cell:
                # the same positions and uvs with zero normals at every corner
                vn.append((0.0, 0.0, 0.0))
                z = len(vn)
                faces.append([(a + 1, a + 1, z), (d + 1, d + 1, z), (c + 1, c + 1, z)])
                faces.append([(a + 1, a + 1, z), (c + 1, c + 1, z), (b + 1, b + 1, z)])
                continue
            # counter-clockwise seen from +Y (x right, z toward the viewer)
            faces.append([(a + 1,) * 3, (d + 1,) * 3, (c + 1,) * 3])
            faces.append([(a + 1,) * 3, (c + 1,) * 3, (b + 1,) * 3])
    # degenerate faces on top of the patch
    p, q, r = index[0, 0], index[1, 0], index[2, 0]
    faces.append([(p + 1,) * 3, (p + 1,) * 3, (q + 1,) * 3])  # repeated index: zero area
    faces.append([(p + 1,) * 3, (q + 1,) * 3, (r + 1,) * 3])  # collinear (y = 0 on the edge)
    s0, s1 = np.array(v[index[3, 3]]), np.array(v[index[4, 3]])
    mid = 0.5 * (s0 + s1) + np.array([0.0, 0.0, 1e-7])
    v.append(tuple(mid))
    vt.append(vt[index[3, 3]])
    vn.append(vn[index[3, 3]])
    m, mn = len(v), len(vn)
    faces.append([(index[3, 3] + 1,) * 3, (m, m, mn), (index[4, 3] + 1,) * 3])  # a sliver
    lines = ["# " + line if line else "#" for line in (__doc__ or "").strip().splitlines()]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vt {s:.9g} {t:.9g}" for s, t in vt]
    lines += [f"vn {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vn]
    lines += ["f " + " ".join(f"{a}/{b}/{c}" for a, b, c in face) for face in faces]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}: {len(v)} vertices, {len(faces)} faces")


def uv_degenerate_quad() -> None:
    """meshes/uv_degenerate_quad.obj: [-1, 1]^2 at y = 0 (normal +Y) in 2 x 2 cells, uv =
    ((x + 1) / 2, (z + 1) / 2) except cell (0, 0), whose two triangles have all three corners
    at the same uv (zero uv area), and cell (1, 1), whose corners' uvs lie on one line (u = v):
    Mitsuba's dp_du is undefined on those four triangles."""
    out = Path("reference_scenes/meshes/uv_degenerate_quad.obj")
    lines = ["# " + line for line in (uv_degenerate_quad.__doc__ or "").splitlines()]
    v, vt, faces = [], [], []
    for j in range(2):
        for i in range(2):
            x0, z0 = -1.0 + i, -1.0 + j
            corners = [(x0, z0), (x0, z0 + 1), (x0 + 1, z0 + 1), (x0 + 1, z0)]
            base = len(v)
            for x, z in corners:
                v.append((x, 0.0, z))
                if (i, j) == (0, 0):
                    # one uv, (1, 40) / 256 after the OBJ v flip: the centre of a texel cell
                    # of brick_height.png where the height is a ramp (the bilinear gradient
                    # is the same all over the cell), so the bump map tilts the normal there
                    # and round-off in uv cannot change the tilt
                    vt.append((1.0 / 256.0, 1.0 - 40.0 / 256.0))
                elif (i, j) == (1, 1):
                    t = (x - x0 + z - z0) / 2
                    vt.append((0.2 + 0.5 * t, 0.2 + 0.5 * t))
                else:
                    vt.append(((x + 1) / 2, 1 - (z + 1) / 2))
            # counter-clockwise seen from +Y
            faces.append([base + 1, base + 2, base + 3])
            faces.append([base + 1, base + 3, base + 4])
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"vt {s:.9g} {t:.9g}" for s, t in vt]
    lines += ["vn 0 1 0"]
    lines += ["f " + " ".join(f"{k}/{k}/1" for k in face) for face in faces]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


def normal_maps() -> None:
    """textures/tilted_normal.png: one normal tilted 35 degrees toward (s + t) / sqrt(2), so a
    wrong tangent frame shows. textures/zero_texel_normal.exr: a flat 4 x 4 float map (0.5, 0.5,
    1) whose top-left 2 x 2 texels are (0.5, 0.5, 0.5): the decoded normal 2 c - 1 is exactly
    zero there."""
    from validate.scene import imageio

    a = np.radians(35.0)
    m = np.array([np.sin(a) / np.sqrt(2), np.sin(a) / np.sqrt(2), np.cos(a)])
    texel = np.clip(np.rint(255.0 * (m + 1.0) / 2.0), 0, 255).astype(np.uint8)
    imageio.write_png("reference_scenes/textures/tilted_normal.png", np.tile(texel, (4, 4, 1)))
    data = np.tile(np.array([0.5, 0.5, 1.0], np.float32), (4, 4, 1))
    data[:2, :2] = 0.5
    imageio.write_exr("reference_scenes/textures/zero_texel_normal.exr", data)
    print("wrote reference_scenes/textures/tilted_normal.png, zero_texel_normal.exr")


if __name__ == "__main__":
    main()
    uv_degenerate_quad()
    normal_maps()
