"""The laser's whole reading as one small C kernel, for many worlds on the CPU.

Compiled by inductor, `sensing.sense` is loops in which every world tests every ray against every wall and
every object in reach, with buffers between the loops and a graph call's overhead. This kernel takes one world
at a time: objects out of the laser's reach are skipped before any ray is tested (broad phase), each test is a
loop over the K rays that the C compiler vectorises, and the 5 values per ray go straight into the observation.
No slots, so crowded worlds need no second reading. It does the eager `sensing.sense`'s float32 operations in
the same order without fused multiply-adds: its readings are the eager ones within 1-2 float32 ulps (torch's
own square roots round a few values the other way).

It is built once per source, compiler and flags (about a second with the system's C compiler, which inductor
needs too), kept in inductor's cache directory beside `qnav.sim.aot`'s packages, and called through ctypes:
torch alone, no extension build. Without a C compiler `load` returns None and the worlds read with the compiled
torch graphs.
"""

from __future__ import annotations

import ctypes
import platform
from functools import cache
from pathlib import Path

import torch

from qnav import cpu

SOURCE = r"""
#include <math.h>
#include <stdint.h>

#define MAX_RAYS 256

/* The nearest hit of a ray from the origin along u on a circle at q (robot-relative), surface mode:
   geometry._ray_circle's float ops. Returns INFINITY when the ray misses. */
static inline float surface_key(float qx, float qy, float ux, float uy, float r2) {
    float along = qx * ux + qy * uy;
    float perp = qx * uy - qy * ux;
    float half = sqrtf(r2 - perp * perp);
    float near = along - half;
    return (along + half > 0.0f) ? (near < 0.0f ? 0.0f : near) : INFINITY;
}

void qnav_sense(
    int64_t B, int64_t K, int64_t S, int64_t N,
    const float* robot_pos, const float* robot_vel, const float* obj_pos, const float* obj_vel,
    const uint8_t* obj_target, const uint8_t* obj_alive, const float* beacon, const int64_t* layout,
    const float* ux, const float* uy, const float* seg, const float* inv_denom,
    float max_range, float radius, int64_t waterworld, float obj_vel_scale, float own_vel_scale,
    float* out)
{
    const float r2 = radius * radius;
    /* farther centres cannot be hit: surface mode, radius + 1 of margin; the demo's test reports points up
       to 2 radii off the ray, so 3 radii (see sensing.slot_count and docs/world.md) */
    const float reach = max_range + (waterworld ? 3.0f : 1.0f) * radius + 1.0f;
    const float reach2 = reach * reach;
    const float far2 = (max_range + 1.0f) * (max_range + 1.0f);
    float wall[MAX_RAYS], best[MAX_RAYS], range[MAX_RAYS], tgt[MAX_RAYS], svx[MAX_RAYS], svy[MAX_RAYS];
    for (int64_t b = 0; b < B; b++) {
        const float ox = robot_pos[2 * b], oy = robot_pos[2 * b + 1];
        /* the world's walls: one layout's, or its own of a pool of layouts (layout_pool) */
        const int64_t plan = layout ? layout[b] : 0;
        const float* walls = seg + plan * S * 4;
        const float* inv_walls = inv_denom + plan * S * K;
        for (int64_t k = 0; k < K; k++) {
            wall[k] = INFINITY; best[k] = INFINITY; range[k] = INFINITY; tgt[k] = 0.0f; svx[k] = 0.0f; svy[k] = 0.0f;
        }
        /* walls: geometry.cast_segments, t and s as products by 1 / (u x e) */
        for (int64_t s = 0; s < S; s++) {
            const float rx = walls[4 * s] - ox, ry = walls[4 * s + 1] - oy;
            const float ex = walls[4 * s + 2], ey = walls[4 * s + 3];
            /* broad phase: a wall farther from the robot than the laser's range (+ 1 against rounding) meets no
               ray within it, so it would leave every wall[k] as it is */
            float c = -(rx * ex + ry * ey) / (ex * ex + ey * ey);
            c = c < 0.0f ? 0.0f : (c > 1.0f ? 1.0f : c);
            const float dx = rx + c * ex, dy = ry + c * ey;
            if (dx * dx + dy * dy > far2) continue;
            const float num = rx * ey - ry * ex;
            const float* inv = inv_walls + s * K;
            if (waterworld) {
                for (int64_t k = 0; k < K; k++) {
                    float t = num * inv[k], along = (rx * uy[k] - ry * ux[k]) * inv[k];
                    int ok = (t > 0.0f) & (t < max_range) & (along > 0.0f) & (along < 1.0f);
                    float hit = ok ? t : INFINITY;
                    wall[k] = hit < wall[k] ? hit : wall[k];
                }
            } else {
                for (int64_t k = 0; k < K; k++) {
                    float t = num * inv[k], along = (rx * uy[k] - ry * ux[k]) * inv[k];
                    int ok = (t > 0.0f) & (t <= max_range) & (along >= 0.0f) & (along <= 1.0f);
                    float hit = ok ? t : INFINITY;
                    wall[k] = hit < wall[k] ? hit : wall[k];
                }
            }
        }
        /* live objects in reach, in index order (ties go to the lower index) */
        for (int64_t n = 0; n < N; n++) {
            const int64_t i = b * N + n;
            if (!obj_alive[i]) continue;
            const float qx = obj_pos[2 * i] - ox, qy = obj_pos[2 * i + 1] - oy;
            if (qx * qx + qy * qy > reach2) continue;
            const float is_target = obj_target[i] ? 1.0f : 0.0f;
            const float vx = obj_vel[2 * i] * obj_vel_scale, vy = obj_vel[2 * i + 1] * obj_vel_scale;
            if (waterworld) { /* the demo's line_point_intersect, quirk included */
                for (int64_t k = 0; k < K; k++) {
                    float perp = fabsf(ux[k] * qy - uy[k] * qx);
                    float upx = qx + perp * uy[k], upy = qy - perp * ux[k];
                    float ua = fabsf(ux[k]) > fabsf(uy[k]) ? upx / ux[k] : upy / uy[k];
                    int ok = (perp <= radius) & (ua > 0.0f) & (ua < max_range);
                    float key = ok ? ua : INFINITY;
                    int closer = key < best[k];
                    best[k] = closer ? key : best[k];
                    range[k] = closer ? sqrtf(upx * upx + upy * upy) : range[k];
                    tgt[k] = closer ? is_target : tgt[k];
                    svx[k] = closer ? vx : svx[k];
                    svy[k] = closer ? vy : svy[k];
                }
            } else {
                for (int64_t k = 0; k < K; k++) {
                    float key = surface_key(qx, qy, ux[k], uy[k], r2);
                    key = key <= max_range ? key : INFINITY;
                    int closer = key < best[k];
                    best[k] = closer ? key : best[k];
                    tgt[k] = closer ? is_target : tgt[k];
                    svx[k] = closer ? vx : svx[k];
                    svy[k] = closer ? vy : svy[k];
                }
            }
        }
        /* sensing.reading: 5 values per ray, then the robot's own velocity */
        float* row = out + b * (5 * K + 2);
        const float bx = beacon ? beacon[2 * b] - ox : 0.0f, by = beacon ? beacon[2 * b + 1] - oy : 0.0f;
        for (int64_t k = 0; k < K; k++) {
            const float hit_range = waterworld ? range[k] : best[k];
            const int item = best[k] < wall[k]; /* walls win ties */
            const int target = item & (tgt[k] > 0.5f), obstacle = item & (tgt[k] < 0.5f);
            float target_val = target ? hit_range / max_range : 1.0f;
            if (beacon) {
                float key = surface_key(bx, by, ux[k], uy[k], r2);
                key = key <= max_range ? key : INFINITY;
                float seen = key < wall[k] ? key / max_range : 1.0f;
                target_val = seen < target_val ? seen : target_val;
            }
            row[5 * k] = (!item & (wall[k] <= max_range)) ? wall[k] / max_range : 1.0f;
            row[5 * k + 1] = target_val;
            row[5 * k + 2] = obstacle ? hit_range / max_range : 1.0f;
            row[5 * k + 3] = item ? svx[k] : 0.0f;
            row[5 * k + 4] = item ? svy[k] : 0.0f;
        }
        row[5 * K] = robot_vel[2 * b] * own_vel_scale;
        row[5 * K + 1] = robot_vel[2 * b + 1] * own_vel_scale;
    }
}
"""

MAX_RAYS = 256  # the kernel's per-ray buffers


def _flags() -> list[str]:
    """The compiler's flags: IEEE float32 as torch computes it (no fused multiply-adds, no fast math; no trapping,
    so the loops' selections vectorise), with AVX2 where the CPU has it."""
    flags = ["-O3", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math"]
    if platform.machine() in ("x86_64", "AMD64") and " avx2" in cpu.cpu_flags():
        flags += ["-mavx2"]
    return flags


def library_path(compiler: str, source: str = SOURCE, name: str = "sense") -> Path:
    """Where a built kernel lives: inductor's cache directory, named by its source, flags and machine."""
    return cpu.library_path(compiler, source, name, _flags())


def build(source: str, name: str) -> ctypes.CDLL | None:
    """The C `source` as a library, built with the system's C compiler on first use and kept at `library_path`;
    None where no C compiler is found, the build fails or the library cannot be written or loaded."""
    path = cpu.build_library(source, name, _flags())
    try:
        return None if path is None else ctypes.CDLL(str(path))
    except OSError:
        return None


@cache
def load() -> ctypes.CDLL | None:
    """The kernel's library (`build`); None where it cannot be built or loaded (the worlds then read with the torch
    graphs)."""
    library = build(SOURCE, "sense")
    if library is None:
        return None
    library.qnav_sense.restype = None
    library.qnav_sense.argtypes = [ctypes.c_int64] * 4 + [ctypes.c_void_p] * 12 + [ctypes.c_float] * 2
    library.qnav_sense.argtypes += [ctypes.c_int64, ctypes.c_float, ctypes.c_float, ctypes.c_void_p]
    return library


def available(device: torch.device, rays: int) -> bool:
    """Whether worlds on `device` with `rays` rays can read with the kernel (the CPU, a C compiler)."""
    return device.type == "cpu" and rays <= MAX_RAYS and load() is not None


def sense(laser, robot_pos, robot_vel, obj_pos, obj_vel, obj_target, obj_alive, beacon=None, layout=None):
    """`sensing.sense` by the kernel: (None, the (B, 5 K + 2) reading); masks bool or uint8, float32 state;
    `layout` (B,) int64: each world's layout in the laser's pool."""
    B, N = obj_pos.shape[:2]
    K, S = laser.ray_dirs.shape[0], laser.segments.shape[-2]
    out = torch.empty(B, 5 * K + 2)
    keep = [
        x.contiguous()
        for x in (robot_pos, robot_vel, obj_pos, obj_vel, obj_target.view(torch.uint8), obj_alive.view(torch.uint8))
    ]
    keep.append(beacon.contiguous() if beacon is not None else None)
    keep.append(layout.contiguous() if layout is not None else None)
    keep += [laser.ray_dirs[:, 0], laser.ray_dirs[:, 1], laser.segments, laser.inv_denom]  # columns: contiguous
    pointers = [None if x is None else x.data_ptr() for x in keep]
    load().qnav_sense(
        B, K, S, N, *pointers, laser.max_range, laser.object_radius, int(laser.waterworld),
        laser.obj_vel_scale, laser.own_vel_scale, out.data_ptr(),
    )  # fmt: skip
    return None, out
