"""The tick's physics and the spawn rounds as small C kernels, for many worlds on the CPU.

Compiled by inductor, `physics.advance` is two graphs whose loops test every object against every wall, and
each graph's call costs dynamo's guards and the Python wrapper (about a tenth of a millisecond); the spawn rounds
(`spawn.free_pick`) are a graph call each for a few hundred candidates. These kernels take one world at a time:

- `advance`: `physics.advance` (the robot's sub-steps, events, the objects' moves and bounces, ageing, the
  waterworld rule, rewards, episode ends). Each circle tests only the walls near it (broad phase): per cell of a
  grid, the walls whose box, grown by `GROW`, meets the cell; a circle whose move or radius needs more, or that
  lies off the grid, tests every wall. A wall farther than the circle's radius plus its move pushes it by
  exactly 0 (`geometry.segment_push`: no overlap, no crossing), so the pushes are those against all walls. The
  float32 operations are the eager ones (`geometry._push_all`, `physics.events_and_objects`) in the same order,
  without fused multiply-adds: the results are the eager tick's within float32 rounding (square roots and the
  eager norms' accumulation).
- `pick`: one round of `spawn.free_pick` (candidates, their wall and robot clearances, the first free one per
  position) merged into the positions still to place, in place; a round where a clearance lies within 2e-3 of
  its bound is left to the exact eager round (`Spawner`), so the answers are always the exact ones.

Built and cached as `qnav.sim.native`'s reading kernel (the system's C compiler, inductor's cache directory,
ctypes): torch alone. Without a C compiler `load` returns None and the worlds tick with the graphs. Not for
`object_collisions` nor `obstacle_motion: social_force`: those keep the graphs. With a `layout_pool` every world
reads its own plan's walls and cell lists.
"""

from __future__ import annotations

import ctypes
import math
from functools import cache

import torch
from torch import Tensor

from qnav.sim import geometry, native

SOURCE = r"""
#include <math.h>
#include <stdint.h>

/* float parameters of the tick */
enum { F_W, F_H, F_RR, F_OR, F_DAMP, F_REFILL_P, F_AGE_P, F_SAFE, F_TARGET, F_OBST, F_STEP, F_WALL, F_IDLE,
       F_IDLE_SPEED, F_SAFE_K, F_SAFE_STEP, F_CELL, F_GROW, F_DELTAS };
/* integer parameters */
enum { I_SUBSTEPS, I_CLAMP, I_SLIDE, I_TERMINATE, I_WATERWORLD, I_REFILL_EVERY, I_MAX_AGE, I_AGE_EVERY,
       I_MAX_STEPS, I_COLS, I_ROWS, I_SAFETY, I_IDLE, I_MOVE };

static inline float maxf(float a, float b) { return a > b ? a : b; }
static inline float minf(float a, float b) { return a < b ? a : b; }

/* geometry._push_all's float ops for one wall w (ax, ay, ex, ey, len2, back x, back y): the circle at p that
   came from q; the push folded into the largest push each way per axis */
static inline void push_wall(const float* w, float px, float py, float qx, float qy, float radius,
                             float* hx, float* lx, float* hy, float* ly) {
    const float ax = w[0], ay = w[1], ex = w[2], ey = w[3], len2 = w[4], bx = w[5], by = w[6];
    const float rx = px - ax, ry = py - ay;
    const float side_now = ex * ry - ey * rx, side_before = ex * (qy - ay) - ey * (qx - ax);
    /* not crossed, and the wall's line (so the wall) farther than the radius by 0.05%, far above float32's
       rounding: the full test's depth would be 0 */
    if (!(side_now * side_before < 0.0f) && side_now * side_now >= 1.001f * radius * radius * len2) return;
    float t = (rx * ex + ry * ey) / len2;
    t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
    const float dx = rx - t * ex, dy = ry - t * ey;
    const float dist = sqrtf(dx * dx + dy * dy);
    const int crossed = (side_now * side_before < 0.0f) & (t > 0.0f) & (t < 1.0f);
    const float sign = side_before > 0.0f ? 1.0f : (side_before < 0.0f ? -1.0f : 0.0f);
    const int use_back = crossed | (dist < 1e-12f);
    const float inv = 1.0f / (dist < 1e-12f ? 1e-12f : dist);
    float depth = crossed ? radius + dist : radius - dist;
    depth = depth < 0.0f ? 0.0f : depth;
    if (depth == 0.0f) return; /* a push of (+-)0: changes neither fold */
    const float push_x = (use_back ? bx * sign : dx * inv) * depth;
    const float push_y = (use_back ? by * sign : dy * inv) * depth;
    *hx = maxf(*hx, push_x); *lx = minf(*lx, push_x);
    *hy = maxf(*hy, push_y); *ly = minf(*ly, push_y);
}

/* segment_push_walls against the walls near p (its cell's list: entries[starts[c]] to entries[starts[c + 1]]) or
   all of them */
static inline void push_walls(const float* walls, int64_t S, const int32_t* starts, const uint16_t* entries,
                              const float* fp, const int64_t* ip, float px, float py, float qx, float qy,
                              float radius, float* out_x, float* out_y) {
    float hx = 0.0f, lx = 0.0f, hy = 0.0f, ly = 0.0f;
    const float cell = fp[F_CELL];
    const int64_t cols = ip[I_COLS], rows = ip[I_ROWS];
    const float need = radius + fabsf(px - qx) + fabsf(py - qy) + 1.0f;
    int used = 0;
    if (need <= fp[F_GROW] && px >= 0.0f && py >= 0.0f) {
        const int64_t col = (int64_t)(px / cell), row = (int64_t)(py / cell);
        if (col < cols && row < rows) {
            const int32_t* at = starts + row * cols + col;
            for (int32_t j = at[0]; j < at[1]; j++)
                push_wall(walls + 7 * entries[j], px, py, qx, qy, radius, &hx, &lx, &hy, &ly);
            used = 1;
        }
    }
    if (!used)
        for (int64_t s = 0; s < S; s++) push_wall(walls + 7 * s, px, py, qx, qy, radius, &hx, &lx, &hy, &ly);
    *out_x = hx + lx;
    *out_y = hy + ly;
}

#define MAX_OBJECTS 4096

int64_t qnav_advance(
    int64_t B, int64_t N, int64_t S, const float* fp, const int64_t* ip, const float* plan_walls,
    const int32_t* plan_starts, const uint16_t* entries, const int64_t* plan, const float* robot_pos,
    const float* robot_vel, const int64_t* action,
    const float* obj_pos, const float* obj_vel, const uint8_t* obj_target, const uint8_t* obj_alive,
    const int64_t* obj_age, const int64_t* steps_in, const int64_t* clock_in, const float* rand,
    float* o_robot_pos, float* o_robot_vel, float* o_obj_pos, float* o_obj_vel, uint8_t* o_alive, int64_t* o_age,
    int64_t* o_steps, int64_t* o_clock, uint8_t* o_need, float* o_reward, uint8_t* o_terminated,
    uint8_t* o_truncated, int32_t* o_caught, int32_t* o_contacts, uint8_t* o_wall, float* o_clearance,
    int64_t* o_respawn_world, int64_t* o_respawn_slot)
{
    int64_t respawns = 0; /* the slots of o_need, listed in row-major order (as nonzero lists them) */
    const float rr = fp[F_RR], orad = fp[F_OR], damping = fp[F_DAMP];
    const int64_t substeps = ip[I_SUBSTEPS];
    const float touch = rr + orad;
    const int terminate = ip[I_TERMINATE] != 0;
    float now_alive[MAX_OBJECTS], seen[MAX_OBJECTS];
    int32_t where[MAX_OBJECTS];
    int64_t near[MAX_OBJECTS];
    const int64_t plan_starts_ints = ip[I_COLS] * ip[I_ROWS] + 1;
    for (int64_t b = 0; b < B; b++) {
        /* the world's walls and cell lists: its plan's of a layout pool (`plan`), else the one set */
        const int64_t k = plan ? plan[b] : 0;
        const float* walls = plan_walls + k * S * 7;
        const int32_t* starts = plan_starts + k * plan_starts_ints;
        /* physics.move_robot */
        const int64_t a = action[b];
        float vx = (robot_vel[2 * b] + fp[F_DELTAS + 2 * a]) * damping;
        float vy = (robot_vel[2 * b + 1] + fp[F_DELTAS + 2 * a + 1]) * damping;
        float x = robot_pos[2 * b], y = robot_pos[2 * b + 1];
        int wall_contact = 0;
        if (ip[I_CLAMP]) {
            const float hi_x = fp[F_W] - 1.0f, hi_y = fp[F_H] - 1.0f;
            x = x + vx; y = y + vy;
            wall_contact = (x < 1.0f) | (x > hi_x) | (y < 1.0f) | (y > hi_y);
            x = minf(maxf(x, 1.0f), hi_x); y = minf(maxf(y, 1.0f), hi_y);
            if (wall_contact) { vx = 0.0f; vy = 0.0f; }
        } else {
            const float n = (float)substeps;
            for (int64_t k = 0; k < substeps; k++) {
                const float qx = x, qy = y;
                x = x + vx / n; y = y + vy / n;
                float push_x, push_y;
                push_walls(walls, S, starts, entries, fp, ip, x, y, qx, qy, rr, &push_x, &push_y);
                x = x + push_x; y = y + push_y;
                const float push_len = sqrtf(push_x * push_x + push_y * push_y);
                const int touched = push_len > 0.0f;
                wall_contact |= touched;
                if (!ip[I_SLIDE]) {
                    if (touched) { vx = 0.0f; vy = 0.0f; }
                } else if (touched) {
                    const float scale = push_len < 1e-12f ? 1e-12f : push_len;
                    const float nx = push_x / scale, ny = push_y / scale;
                    const float into = minf(vx * nx + vy * ny, 0.0f);
                    vx = vx - into * nx; vy = vy - into * ny;
                }
            }
        }
        o_robot_pos[2 * b] = x; o_robot_pos[2 * b + 1] = y;
        o_robot_vel[2 * b] = vx; o_robot_vel[2 * b + 1] = vy;

        /* physics.events_and_objects, in passes over the world's objects that the compiler vectorises, the wall
           tests apart for the objects near a wall */
        const int64_t clock = clock_in[b] + 1, steps = steps_in[b] + 1;
        const float* pos = obj_pos + 2 * b * N;
        const float* vel = obj_vel + 2 * b * N;
        float* out_pos = o_obj_pos + 2 * b * N;
        float* out_vel = o_obj_vel + 2 * b * N;
        const uint8_t* alive_in = obj_alive + b * N;
        const uint8_t* target_in = obj_target + b * N;
        int32_t caught = 0, contacts = 0;
        for (int64_t n = 0; n < N; n++) {
            const float alive = alive_in[n] ? 1.0f : 0.0f, is_target = target_in[n] ? 1.0f : 0.0f;
            const float px = pos[2 * n], py = pos[2 * n + 1];
            const float gx = px - x, gy = py - y;
            const float gap = sqrtf(gx * gx + gy * gy) - touch;
            const float touching = gap < 0.0f ? alive : 0.0f;
            caught += (touching * is_target) > 0.5f;
            contacts += (touching * (1.0f - is_target)) > 0.5f;
            const float obstacle = alive * (1.0f - is_target);
            seen[n] = obstacle > 0.5f ? gap : INFINITY;
            const float removed = terminate ? touching * is_target : touching;
            now_alive[n] = alive * (1.0f - removed);
        }
        float lanes[8] = {INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY, INFINITY};
        int64_t n8 = 0;
        for (; n8 + 8 <= N; n8 += 8)
            for (int l = 0; l < 8; l++) lanes[l] = seen[n8 + l] < lanes[l] ? seen[n8 + l] : lanes[l];
        for (; n8 < N; n8++) lanes[0] = seen[n8] < lanes[0] ? seen[n8] : lanes[0];
        float clearance = lanes[0];
        for (int l = 1; l < 8; l++) clearance = lanes[l] < clearance ? lanes[l] : clearance;
        if (!ip[I_MOVE]) { /* object_speed 0: the objects stay where they are */
            for (int64_t n = 0; n < 2 * N; n++) { out_pos[n] = pos[n]; out_vel[n] = vel[n]; }
        } else if (ip[I_CLAMP]) {
            const float hi_x = fp[F_W] - 1.0f, hi_y = fp[F_H] - 1.0f;
            for (int64_t n = 0; n < N; n++) { /* physics.move_objects: the demo's sign flips */
                const float px = pos[2 * n], py = pos[2 * n + 1], vx0 = vel[2 * n], vy0 = vel[2 * n + 1];
                float mx = px + vx0, my = py + vy0;
                const float wx = ((mx < 1.0f) | (mx > hi_x)) ? -vx0 : vx0;
                const float wy = ((my < 1.0f) | (my > hi_y)) ? -vy0 : vy0;
                mx = minf(maxf(mx, 1.0f), hi_x); my = minf(maxf(my, 1.0f), hi_y);
                const int live = now_alive[n] > 0.5f;
                out_pos[2 * n] = live ? mx : px; out_pos[2 * n + 1] = live ? my : py;
                out_vel[2 * n] = live ? wx : vx0; out_vel[2 * n + 1] = live ? wy : vy0;
            }
        } else {
            const float cell = fp[F_CELL], grow = fp[F_GROW];
            const int32_t cols = (int32_t)ip[I_COLS], rows = (int32_t)ip[I_ROWS];
            for (int64_t n = 0; n < N; n++) { /* move; each live object's cell, or -1: test every wall */
                const float px = pos[2 * n], py = pos[2 * n + 1], vx0 = vel[2 * n], vy0 = vel[2 * n + 1];
                const float mx = px + vx0, my = py + vy0;
                const int live = now_alive[n] > 0.5f;
                out_pos[2 * n] = live ? mx : px; out_pos[2 * n + 1] = live ? my : py;
                out_vel[2 * n] = vx0; out_vel[2 * n + 1] = vy0;
                const float need = orad + fabsf(mx - px) + fabsf(my - py) + 1.0f;
                const float cx = mx / cell, cy = my / cell;
                const int inside =
                    (need <= grow) & (cx >= 0.0f) & (cy >= 0.0f) & (cx < (float)cols) & (cy < (float)rows);
                const int32_t col = inside ? (int32_t)cx : 0, row = inside ? (int32_t)cy : 0;
                where[n] = live ? (inside ? row * cols + col : -1) : -2;
            }
            int64_t m = 0;
            for (int64_t n = 0; n < N; n++) { /* list the live objects near a wall */
                const int32_t w = where[n];
                const int listed = w >= 0 ? starts[w + 1] > starts[w] : w == -1;
                near[m] = n;
                m += listed;
            }
            for (int64_t j = 0; j < m; j++) { /* the walls' pushes and bounces */
                const int64_t n = near[j];
                const float px = pos[2 * n], py = pos[2 * n + 1];
                float mx = out_pos[2 * n], my = out_pos[2 * n + 1], wx = vel[2 * n], wy = vel[2 * n + 1];
                float push_x, push_y;
                push_walls(walls, S, starts, entries, fp, ip, mx, my, px, py, orad, &push_x, &push_y);
                mx = mx + push_x; my = my + push_y;
                const float push_len = sqrtf(push_x * push_x + push_y * push_y);
                if (push_len > 0.0f) {
                    const float scale = push_len < 1e-12f ? 1e-12f : push_len;
                    const float nx = push_x / scale, ny = push_y / scale;
                    const float into = wx * nx + wy * ny;
                    if (into < 0.0f) { wx = wx - 2.0f * into * nx; wy = wy - 2.0f * into * ny; }
                }
                out_pos[2 * n] = mx; out_pos[2 * n + 1] = my;
                out_vel[2 * n] = wx; out_vel[2 * n + 1] = wy;
            }
        }
        for (int64_t n = 0; n < N; n++) o_age[b * N + n] = obj_age[b * N + n] + (int64_t)(alive_in[n] != 0);
        if (!ip[I_WATERWORLD]) {
            int32_t dead = 0;
            for (int64_t n = 0; n < N; n++) {
                const uint8_t alive = now_alive[n] > 0.5f;
                o_alive[b * N + n] = alive;
                o_need[b * N + n] = 1 - alive;
                dead += 1 - alive;
            }
            if (dead)
                for (int64_t n = 0; n < N; n++) {
                    o_respawn_world[respawns] = b;
                    o_respawn_slot[respawns] = n;
                    respawns += o_need[b * N + n];
                }
        } else { /* the demo's removal by age, then its trickle refill: the first dead slot */
            int64_t live = 0, first_dead = -1;
            const int64_t check_age = clock % ip[I_AGE_EVERY] == 0;
            for (int64_t n = 0; n < N; n++) {
                int alive = now_alive[n] > 0.5f;
                if (check_age && alive && o_age[b * N + n] > ip[I_MAX_AGE] && rand[b * (N + 1) + 1 + n] < fp[F_AGE_P])
                    alive = 0;
                o_alive[b * N + n] = (uint8_t)alive;
                o_need[b * N + n] = 0;
                live += alive;
                if (!alive && first_dead < 0) first_dead = n;
            }
            const int refill = (live < N) & (clock % ip[I_REFILL_EVERY] == 0) & (rand[b * (N + 1)] < fp[F_REFILL_P]);
            if (refill && first_dead >= 0) {
                o_need[b * N + first_dead] = 1;
                o_respawn_world[respawns] = b;
                o_respawn_slot[respawns] = first_dead;
                respawns++;
            }
        }
        float reward = fp[F_TARGET] * (float)caught + fp[F_OBST] * (float)contacts + fp[F_STEP];
        reward = reward + fp[F_WALL] * (float)wall_contact;
        if (ip[I_IDLE]) reward = reward + fp[F_IDLE] * (float)(sqrtf(vx * vx + vy * vy) < fp[F_IDLE_SPEED]);
        if (ip[I_SAFETY]) {
            const int near = clearance < fp[F_SAFE];
            const float shortfall = 1.0f - (clearance < 0.0f ? 0.0f : clearance) / fp[F_SAFE];
            reward = reward - (near ? fp[F_SAFE_K] * shortfall + fp[F_SAFE_STEP] : 0.0f);
        }
        const int terminated = ip[I_TERMINATE] ? contacts > 0 : 0;
        o_reward[b] = reward;
        o_terminated[b] = (uint8_t)terminated;
        o_truncated[b] = (uint8_t)(ip[I_MAX_STEPS] >= 0 ? (steps >= ip[I_MAX_STEPS]) & !terminated : 0);
        o_caught[b] = caught; o_contacts[b] = contacts;
        o_wall[b] = (uint8_t)wall_contact;
        o_clearance[b] = clearance;
        o_steps[b] = steps; o_clock[b] = clock;
    }
    return respawns;
}

/* One round of spawn.free_pick (not exact: float32 clearances) for the positions still to place, merged into out
   (n, count, 2) and todo (n, count) in place (the first round: written whole). Returns how many positions are
   left to place, or -1 when a clearance lies within 2e-3 of its bound (nothing written: the caller redoes the
   round exactly). places (n, P, 2) or none (P = 0). */
int64_t qnav_pick(
    int64_t n, int64_t count, int64_t tries, const float* unit, const float* lo, const float* span,
    float reach, const float* places, int64_t P, float clear, const float* seg, int64_t S, int64_t every_point,
    int64_t first_round, float* out, uint8_t* todo, float* scratch, uint8_t* scratch_found,
    const int64_t* layout, const uint8_t* blocked, int64_t grid_rows, int64_t grid_cols, float cell,
    int64_t* close)
{
    const int64_t positions = n * count;
    int64_t closes = 0;
    for (int64_t j = 0; j < positions; j++) {
        if (!first_round && !todo[j]) continue;
        const int64_t w = j / count;
        /* the world's layout of a pool (`layout`), else the one: its walls and its reachable grid (if any) */
        const int64_t plan = layout ? layout[w] : 0;
        const float* walls = seg + plan * 4 * S;
        const uint8_t* grid = blocked ? blocked + plan * grid_rows * grid_cols : 0;
        int64_t first = -1, too_close = 0;
        /* the first free candidate is the answer: later ones are not tested, nor, for a candidate, the clearances
           after the first that rules it out (each test's answer is the exact one unless it flags too_close) */
        for (int64_t k = 0; k < tries && !too_close && first < 0; k++) {
            const float* u = unit + 2 * (j * tries + k);
            const float cx = lo[0] + u[0] * span[0], cy = lo[1] + u[1] * span[1];
            int ok = 1;
            if (!every_point) {
                if (grid) { /* spawn.on_reachable_cells */
                    int64_t row = (int64_t)(cy / cell), col = (int64_t)(cx / cell);
                    row = row < 0 ? 0 : (row > grid_rows - 1 ? grid_rows - 1 : row);
                    col = col < 0 ? 0 : (col > grid_cols - 1 ? grid_cols - 1 : col);
                    ok = !grid[row * grid_cols + col];
                }
                if (ok) {
                    float best = INFINITY;
                    for (int64_t s = 0; s < S; s++) {
                        const float rx = cx - walls[4 * s], ry = cy - walls[4 * s + 1];
                        const float ex = walls[4 * s + 2], ey = walls[4 * s + 3];
                        float t = (rx * ex + ry * ey) / (ex * ex + ey * ey);
                        t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
                        const float dx = rx - t * ex, dy = ry - t * ey;
                        const float d2 = dx * dx + dy * dy;
                        best = d2 < best ? d2 : best;
                    }
                    const float wall = sqrtf(best);
                    too_close |= fabsf(wall - reach) < 2e-3f;
                    ok = wall >= reach;
                }
                if (ok && P > 0) {
                    float near = INFINITY;
                    for (int64_t p = 0; p < P; p++) {
                        const float dx = cx - places[2 * (w * P + p)], dy = cy - places[2 * (w * P + p) + 1];
                        const float d2 = dx * dx + dy * dy;
                        near = d2 < near ? d2 : near;
                    }
                    const float gap = sqrtf(near);
                    too_close |= fabsf(gap - clear) < 2e-3f;
                    ok = gap >= clear;
                }
            }
            if (k == 0) { scratch[2 * j] = cx; scratch[2 * j + 1] = cy; }
            if (ok && first < 0) { first = k; scratch[2 * j] = cx; scratch[2 * j + 1] = cy; }
        }
        scratch_found[j] = too_close ? 2 : first >= 0;
        if (too_close) close[1 + closes++] = j;
    }
    close[0] = closes;
    int64_t left = 0;
    for (int64_t j = 0; j < positions; j++) {
        if (scratch_found[j] == 2) continue; /* a clearance within float32 rounding of its bound: the caller's */
        if (first_round) {
            out[2 * j] = scratch[2 * j]; out[2 * j + 1] = scratch[2 * j + 1];
            todo[j] = !scratch_found[j];
        } else if (todo[j] && scratch_found[j]) {
            out[2 * j] = scratch[2 * j]; out[2 * j + 1] = scratch[2 * j + 1];
            todo[j] = 0;
        }
        left += todo[j];
    }
    return left;
}
"""

MAX_OBJECTS = 4096  # the kernel's per-world buffers
MAX_WALLS = 65535  # the cell lists' uint16 wall indices
CELL = 10.0  # the broad phase's grid cell side, world units
GROW = 8.0  # a cell lists the walls within a circle's radius + GROW of it: moves up to about GROW - 1 per tick


@cache
def load() -> ctypes.CDLL | None:
    """The kernels' library (`native.build`); None where no C compiler is found or the build fails."""
    library = native.build(SOURCE, "tick")
    if library is None:
        return None
    library.qnav_advance.restype = ctypes.c_int64
    library.qnav_advance.argtypes = [ctypes.c_int64] * 3 + [ctypes.c_void_p] * 35
    library.qnav_pick.restype = ctypes.c_int64
    library.qnav_pick.argtypes = [ctypes.c_int64] * 3 + [ctypes.c_void_p] * 3 + [ctypes.c_float, ctypes.c_void_p]
    library.qnav_pick.argtypes += [ctypes.c_int64, ctypes.c_float, ctypes.c_void_p] + [ctypes.c_int64] * 3
    library.qnav_pick.argtypes += [ctypes.c_void_p] * 6 + [ctypes.c_int64] * 2 + [ctypes.c_float, ctypes.c_void_p]
    return library


def cell_lists(walls: geometry.Walls, width: float, height: float, grow: float) -> tuple[Tensor, Tensor, int, int]:
    """Per cell of the grid (rows x cols, row-major), the walls that meet the cell grown by `grow`
    (`geometry.segments_near_boxes`), as compressed rows: `starts` (cells + 1,) int32, where cell c's walls are
    `entries[starts[c]:starts[c + 1]]` (int32 indices, in order); and cols, rows. Compact, so that a pool's plans
    stay in cache: a 64-plan pool's lists take 1.2 MB, not the 4.5 MB of a padded row per cell, and its physics
    ticks 1.14x as fast."""
    cols, rows = max(1, math.ceil(width / CELL)), max(1, math.ceil(height / CELL))
    a, e = walls.seg_a.cpu().double(), walls.seg_e.cpu().double()
    cx = torch.arange(cols, dtype=torch.float64).repeat(rows) * CELL  # (C,) the cells' corners
    cy = torch.arange(rows, dtype=torch.float64).repeat_interleave(cols) * CELL
    near = geometry.segments_near_boxes(
        torch.cat((a, a + e), -1), cx - grow, cy - grow, cx + CELL + grow, cy + CELL + grow
    )
    starts = torch.zeros(len(cx) + 1, dtype=torch.int32)
    torch.cumsum(near.sum(-1), 0, out=starts[1:])
    entries = near.nonzero()[:, 1].to(torch.int32)  # row-major: cell by cell, each cell's walls in order
    return starts, entries, cols, rows


def supports(physics) -> bool:
    """Whether `advance` runs `physics`: on the CPU, no object collisions, no social force, at most `MAX_WALLS`
    walls (its cell lists hold wall indices as uint16)."""
    walls = physics.walls
    count = walls.pool.shape[1] if isinstance(walls, geometry.WorldWalls) else len(walls.kinds)
    return (
        physics.action_deltas.device.type == "cpu"
        and count <= MAX_WALLS
        and not physics.object_collisions
        and physics.social_force is None
        and 0 < physics.num_objects <= MAX_OBJECTS
        and load() is not None
    )


class Advance:
    """`physics.advance(physics, ...)` by the C kernel: the same arguments and results (masks as uint8)."""

    def __init__(self, physics) -> None:
        p, r = physics, physics.reward
        if isinstance(p.walls, geometry.WorldWalls):  # a layout pool: every plan's walls and cell lists, in turn
            plans = [geometry.Walls(seg[:, :2], seg[:, 2:] - seg[:, :2]) for seg in p.walls.pool.cpu()]
            self.plan = p.walls.plan  # each world's plan, which `WorldWalls.assign` changes in place
        else:
            plans, self.plan = [p.walls], None
        self.S = len(plans[0].kinds)
        rows = [[(*c[:4], float(w.len2[s]), *c[4:]) for s, c in enumerate(w.consts)] or [[0.0] * 7] for w in plans]
        self.walls = torch.tensor(rows, dtype=torch.float32).contiguous()  # (plans, S, 7)
        # a circle tests its cell's list when its radius + move + 1 is at most the cells' growth
        grow = GROW + max(p.robot_radius, p.object_radius)
        lists = [cell_lists(w, p.width, p.height, grow) for w in plans]
        cols, grid_rows = lists[0][2], lists[0][3]
        base = torch.tensor([0] + [len(entries) for _, entries, *_ in lists]).cumsum(0)
        # every plan's starts, offset into one array of every plan's entries
        self.starts = torch.stack([starts + int(b) for (starts, *_), b in zip(lists, base[:-1], strict=True)])
        self.entries = torch.cat([entries for _, entries, *_ in lists]).to(torch.uint16).contiguous()
        safety = (r.safety_penalty > 0 or r.safety_step > 0) and p.safety_distance > 0
        floats = [p.width, p.height, p.robot_radius, p.object_radius, p.damping, p.refill_prob, p.age_removal_prob]
        floats += [p.safety_distance, r.target, r.obstacle, r.step, r.wall, r.idle, r.idle_speed, r.safety_penalty]
        floats += [r.safety_step, CELL, grow, *p.action_deltas.reshape(-1).tolist()]
        self.floats = torch.tensor(floats, dtype=torch.float32)
        ints = [p.substeps, p.clamp, p.slide, p.terminate_on_contact, p.waterworld_respawn, p.refill_every, p.max_age]
        ints += [p.age_check_every, -1 if p.max_steps is None else p.max_steps, cols, grid_rows, safety]
        ints += [p.reward.idle != 0, p.object_speed > 0]
        self.ints = torch.tensor([int(v) for v in ints], dtype=torch.int64)
        self.N = p.num_objects
        self.library = load()
        self._constants = [x.data_ptr() for x in (self.floats, self.ints, self.walls, self.starts, self.entries)]
        self._constants.append(None if self.plan is None else self.plan.data_ptr())
        # the kernel's list of the slots to respawn (`respawns`), grown as needed, and the last call's count
        self._respawn_world, self._respawn_slot = torch.empty(0, dtype=torch.int64), torch.empty(0, dtype=torch.int64)
        self._respawns = 0

    def respawns(self) -> tuple[Tensor, Tensor] | None:
        """The last call's slots to respawn as `need.nonzero(as_tuple=True)` gives them (worlds, slots), listed
        by the kernel; None when there are none."""
        if not self._respawns:
            return None
        return self._respawn_world[: self._respawns].clone(), self._respawn_slot[: self._respawns].clone()

    def outputs(self, B: int) -> list[Tensor]:
        """Fresh tensors for one call's results (the world keeps them as its state)."""
        N, f32, u8, i64, i32 = self.N, torch.float32, torch.uint8, torch.int64, torch.int32
        shapes = [((B, 2), f32), ((B, 2), f32), ((B, N, 2), f32), ((B, N, 2), f32), ((B, N), u8), ((B, N), i64)]
        shapes += [((B,), i64), ((B,), i64), ((B, N), u8), ((B,), f32), ((B,), u8), ((B,), u8), ((B,), i32)]
        shapes += [((B,), i32), ((B,), u8), ((B,), f32)]
        return [torch.empty(shape, dtype=dtype) for shape, dtype in shapes]

    def __call__(self, robot_pos, robot_vel, action, obj_pos, obj_vel, target, alive, age, steps, clock, rand):
        inputs = [x.contiguous() for x in (robot_pos, robot_vel, action, obj_pos, obj_vel, target, alive, age)]
        inputs += [steps.contiguous(), clock.contiguous(), None if rand is None else rand.contiguous()]
        outs = self.outputs(obj_pos.shape[0])
        B = obj_pos.shape[0]
        if self._respawn_world.numel() < B * self.N:
            self._respawn_world = torch.empty(B * self.N, dtype=torch.int64)
            self._respawn_slot = torch.empty(B * self.N, dtype=torch.int64)
        pointers = [None if x is None else x.data_ptr() for x in inputs + outs]
        pointers += [self._respawn_world.data_ptr(), self._respawn_slot.data_ptr()]
        self._respawns = self.library.qnav_advance(B, self.N, self.S, *self._constants, *pointers)
        pos, vel, opos, ovel, alive, age, steps, clock, need, reward, term, trunc, caught, contacts, wall, clear = outs
        state = (pos, vel, opos, ovel, inputs[5], alive, age, steps, clock)
        events = (reward, term.view(torch.bool), trunc.view(torch.bool), caught, contacts, wall.view(torch.bool), clear)
        return state, need, events


class Pick:
    """`Spawner.free`'s rounds by the C kernel: in one layout or a pool's (`layout_pool`), with or without a
    reachable grid."""

    def __init__(self, space) -> None:
        self.space = space
        self.segments = torch.cat((space.seg_a, space.seg_e), -1).contiguous()  # (S, 4) or a pool's (P, S, 4)
        blocked = space.blocked
        self.blocked = None if blocked is None else blocked.to(torch.uint8).contiguous()  # (rows, cols) or (P, ...)
        self.grid = (0, 0) if blocked is None else tuple(blocked.shape[-2:])
        self.library = load()
        self._scratch = torch.empty(0)  # the kernel's own buffers, grown as needed: (positions, 2) float32, then
        self._found = torch.empty(0, dtype=torch.uint8)  # (positions,) uint8
        self._close = torch.empty(1, dtype=torch.int64)  # (1 + positions,): how many positions are close, which

    def round(
        self,
        unit: Tensor,
        lo: Tensor,
        span: Tensor,
        reach: float,
        places: Tensor | None,
        first: bool,
        out,
        todo,
        layout: Tensor | None = None,
    ) -> tuple[int, Tensor]:
        """One round merged into `out`, `todo` (n, count): how many positions are left of those merged, and the
        positions (flat indices) left out, where a clearance came within float32 rounding of its bound (the caller
        decides them exactly). `layout` (n,): each world's layout of the pool."""
        n, count, tries = unit.shape[:3]
        if self._found.numel() < n * count:
            self._scratch, self._found = torch.empty(2 * n * count), torch.empty(n * count, dtype=torch.uint8)
            self._close = torch.empty(1 + n * count, dtype=torch.int64)
        P = 0 if places is None else places.shape[1]
        left = self.library.qnav_pick(
            n, count, tries, unit.data_ptr(), lo.data_ptr(), span.data_ptr(), reach,
            None if places is None else places.data_ptr(), P, self.space.robot_radius + reach,
            self.segments.data_ptr(), self.segments.shape[-2], int(self.space.clamp), int(first),
            out.data_ptr(), todo.data_ptr(), self._scratch.data_ptr(), self._found.data_ptr(),
            None if layout is None else layout.contiguous().data_ptr(),
            None if self.blocked is None else self.blocked.data_ptr(), *self.grid, self.space.cell,
            self._close.data_ptr(),
        )  # fmt: skip
        return left, self._close[1 : 1 + int(self._close[0])].clone()
