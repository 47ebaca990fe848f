"""Visual meshes of the robot (``models/meshes/*.stl``), generated with numpy and trimesh.

The meshes are purely visual (no contacts, no inertia: every body's inertia is given explicitly
in ``models/needlebot.xml``). Regenerate them with ``python -m needlebot.plant.meshes [DIR]``.

All meshes are centred on their own origin and symmetric about it, so that MuJoCo's re-centring
of mesh frames does not move them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from needlebot.core.atomic import atomic_path

#: Default output directory: ``models/meshes`` next to the package.
MESH_DIR = Path(__file__).resolve().parents[2] / "models" / "meshes"


@dataclass(frozen=True)
class MeshParams:
    """Dimensions of the visual meshes (m). Visual only: they do not change the physics.

    Attributes:
        thread_x_length, thread_y_length: length of the x and y lead screws' threaded rods (m).
        thread_root_radius, thread_crest_radius: radii of the thread's root and crest (m).
        thread_pitch: visual pitch of the thread (m); a coarse pitch reads better on screen.
        thread_angular_segments, thread_rows_per_pitch: mesh resolution; coarse on purpose (the
            screws are a few pixels wide in a frame of the whole robot, and every triangle costs
            render time on a software rasteriser).
        gimbal_ring_*: ring of block b's gimbal (inner/outer radius, height) (m).
        socket_ring_*: ring of block a's sleeve socket (m).
        tip_length, tip_radius: the needle's conical tip (m).
    """

    thread_x_length: float = 0.24
    thread_y_length: float = 0.18
    thread_root_radius: float = 0.0032
    thread_crest_radius: float = 0.0042
    thread_pitch: float = 0.006
    thread_angular_segments: int = 10
    thread_rows_per_pitch: int = 4
    gimbal_ring_inner: float = 0.0065
    gimbal_ring_outer: float = 0.0085
    gimbal_ring_height: float = 0.004
    socket_ring_inner: float = 0.0045
    socket_ring_outer: float = 0.0075
    socket_ring_height: float = 0.006
    tip_length: float = 0.005
    tip_radius: float = 0.0006


def threaded_rod(p: MeshParams, length: float) -> trimesh.Trimesh:
    """A closed threaded rod of ``length`` (m) along z, centred on the origin; its radius is a
    helical wave."""
    n_theta = p.thread_angular_segments
    n_rows = int(round(length / p.thread_pitch * p.thread_rows_per_pitch)) + 1
    theta = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    z = np.linspace(-length / 2, length / 2, n_rows)
    tt, zz = np.meshgrid(theta, z)  # (rows, n_theta)
    phase = np.mod(zz / p.thread_pitch - tt / (2 * np.pi), 1.0)
    wave = 1.0 - 2.0 * np.abs(phase - 0.5)  # triangle wave in [0, 1]
    r = p.thread_root_radius + (p.thread_crest_radius - p.thread_root_radius) * wave
    verts = np.column_stack([(r * np.cos(tt)).ravel(), (r * np.sin(tt)).ravel(), zz.ravel()])
    faces = []
    for i in range(n_rows - 1):
        for j in range(n_theta):
            a = i * n_theta + j
            b = i * n_theta + (j + 1) % n_theta
            c = a + n_theta
            e = b + n_theta
            faces += [[a, b, e], [a, e, c]]
    # End caps: a fan around a centre vertex at each end.
    bottom = len(verts)
    top = bottom + 1
    verts = np.vstack([verts, [0, 0, z[0]], [0, 0, z[-1]]])
    last = (n_rows - 1) * n_theta
    for j in range(n_theta):
        faces.append([bottom, (j + 1) % n_theta, j])
        faces.append([top, last + j, last + (j + 1) % n_theta])
    mesh = trimesh.Trimesh(vertices=verts, faces=np.array(faces), process=True)
    mesh.fix_normals()
    return mesh


def ring(inner: float, outer: float, height: float) -> trimesh.Trimesh:
    """A flat ring (annulus) around z, centred on the origin."""
    return trimesh.creation.annulus(r_min=inner, r_max=outer, height=height, sections=48)


def needle_tip(p: MeshParams) -> trimesh.Trimesh:
    """The needle's conical tip along z, apex at -tip_length/2, centred on the origin."""
    cone = trimesh.creation.cone(radius=p.tip_radius, height=p.tip_length, sections=24)
    # trimesh's cone has its base at z = 0 and apex at +height: flip and centre it.
    cone.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    cone.apply_translation([0, 0, p.tip_length / 2])
    return cone


def generate(out_dir: Path = MESH_DIR, params: MeshParams = MeshParams()) -> list[Path]:
    """Write every mesh as binary STL into ``out_dir``; returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    meshes = {
        "thread_x.stl": threaded_rod(params, params.thread_x_length),
        "thread_y.stl": threaded_rod(params, params.thread_y_length),
        "gimbal_ring.stl": ring(
            params.gimbal_ring_inner, params.gimbal_ring_outer, params.gimbal_ring_height
        ),
        "socket_ring.stl": ring(
            params.socket_ring_inner, params.socket_ring_outer, params.socket_ring_height
        ),
        "needle_tip.stl": needle_tip(params),
    }
    paths = []
    for name, mesh in meshes.items():
        path = out_dir / name
        with atomic_path(path) as tmp:
            mesh.export(tmp, file_type="stl")
        paths.append(path)
    return paths


if __name__ == "__main__":  # pragma: no cover
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else MESH_DIR
    for written in generate(target):
        print(written)
