"""MLS-MPM clay (optional dependency: taichi), the PlasticineLab model.

Elasto-plastic clay: fixed-corotated elasticity with von Mises plasticity (return mapping on
the Hencky strain, as PlasticineLab), MLS-MPM transfers with quadratic B-splines. The fingers
are kinematic boxes (grid nodes inside lose the velocity into the finger, with Coulomb
friction on the rest), the stage is a sticky floor. A grasp: descend to z, close to width, hold, open,
retreat, settle. Simulation units: the domain (0.16 m) is 1; gravity and speeds are scaled.
Volume = sum over particles of p_vol * det(F) (plastic flow preserves it; elastic
compression is small).
"""

import numpy as np

from sculpt_msgs_py.cell_config import CellConfig

from .voxel import exposed_faces, sample_surface

_TAICHI_READY = False


def _ti():
    global _TAICHI_READY
    import taichi as ti
    if not _TAICHI_READY:
        ti.init(arch=ti.cpu, cpu_max_num_threads=2, default_fp=ti.f32, log_level=ti.ERROR,
                offline_cache=True)
        _TAICHI_READY = True
    return ti


class MpmClay:
    DOMAIN = 0.16          # m, edge of the simulated cube (stage centre at x = y = 0.5)

    def __init__(self, cell: CellConfig, seed: int = 0, n_grid: int = 32, spacing: float = 0.0031,
                 dt: float = 4e-4, youngs: float = 2e3, poisson: float = 0.2,
                 yield_stress: float = 20.0, finger_speed: float = 2.0, friction: float = 0.5):
        ti = _ti()
        self.ti, self.cell, self.seed = ti, cell, seed
        self.n_grid, self.dt = n_grid, dt
        self.dx = 1.0 / n_grid
        self.spacing = spacing / self.DOMAIN
        self.finger_speed = finger_speed
        self.friction = friction
        self.mu, self.la = youngs / (2 * (1 + poisson)), youngs * poisson / (
            (1 + poisson) * (1 - 2 * poisson))
        self.yield_stress = yield_stress
        self.origin = np.array([cell.stage.centre[0] - self.DOMAIN / 2,
                                cell.stage.centre[1] - self.DOMAIN / 2,
                                cell.stage.top_z - 3 * self.dx * self.DOMAIN])
        size = np.asarray(cell.clay.size) / self.DOMAIN
        counts = np.maximum(1, np.round(size / self.spacing).astype(int))
        self.n = int(np.prod(counts))
        self.block_counts = counts
        self.p_vol = float(np.prod(size) / self.n)
        # (no `from __future__ import annotations` here: taichi reads the kernel annotations)
        self.x = ti.Vector.field(3, ti.f32, self.n)
        self.v = ti.Vector.field(3, ti.f32, self.n)
        self.C = ti.Matrix.field(3, 3, ti.f32, self.n)
        self.F = ti.Matrix.field(3, 3, ti.f32, self.n)
        self.grid_v = ti.Vector.field(3, ti.f32, (n_grid,) * 3)
        self.grid_m = ti.field(ti.f32, (n_grid,) * 3)
        self._build_kernels()
        self.reset(seed)

    # --- kernels -------------------------------------------------------------------------
    def _build_kernels(self):
        ti = self.ti
        n_grid, dx, inv_dx, dt = self.n_grid, self.dx, 1.0 / self.dx, self.dt
        p_vol, p_mass = self.p_vol, self.p_vol * 1.0
        mu, la, yield_stress = self.mu, self.la, self.yield_stress
        gravity = -9.8 / self.DOMAIN
        floor = 3
        friction = self.friction
        x, v, C, F, grid_v, grid_m = self.x, self.v, self.C, self.F, self.grid_v, self.grid_m
        n = self.n

        @ti.kernel
        def substep(fx: ti.f32, fy: ti.f32, fz: ti.f32, c: ti.f32, s: ti.f32, gap: ti.f32,
                    thick: ti.f32, pad: ti.f32, pad_h: ti.f32, vz: ti.f32, vclose: ti.f32):
            for I in ti.grouped(grid_m):
                grid_v[I] = ti.Vector.zero(ti.f32, 3)
                grid_m[I] = 0.0
            for p in range(n):
                base = (x[p] * inv_dx - 0.5).cast(int)
                fx_ = x[p] * inv_dx - base.cast(ti.f32)
                w = [0.5 * (1.5 - fx_) ** 2, 0.75 - (fx_ - 1) ** 2, 0.5 * (fx_ - 0.5) ** 2]
                F[p] = (ti.Matrix.identity(ti.f32, 3) + dt * C[p]) @ F[p]
                U, sig, V = ti.svd(F[p])
                eps = ti.Vector([ti.log(ti.max(sig[i, i], 1e-4)) for i in ti.static(range(3))])
                eps_hat = eps - eps.sum() / 3
                norm = eps_hat.norm() + 1e-8
                dg = norm - yield_stress / (2 * mu)
                if dg > 0:                            # von Mises return mapping
                    eps -= dg / norm * eps_hat
                    sig = ti.Matrix([[ti.exp(eps[0]), 0, 0], [0, ti.exp(eps[1]), 0],
                                     [0, 0, ti.exp(eps[2])]])
                    F[p] = U @ sig @ V.transpose()
                J = F[p].determinant()
                R = U @ V.transpose()
                stress = 2 * mu * (F[p] - R) @ F[p].transpose() + \
                    ti.Matrix.identity(ti.f32, 3) * la * J * (J - 1)
                stress = (-dt * p_vol * 4 * inv_dx * inv_dx) * stress
                affine = stress + p_mass * C[p]
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = (off.cast(ti.f32) - fx_) * dx
                    weight = w[i][0] * w[j][1] * w[k][2]
                    grid_v[base + off] += weight * (p_mass * v[p] + affine @ dpos)
                    grid_m[base + off] += weight * p_mass
            for I in ti.grouped(grid_m):
                if grid_m[I] > 0:
                    grid_v[I] /= grid_m[I]
                    grid_v[I][2] += dt * gravity
                    pos = I.cast(ti.f32) * dx
                    du = (pos[0] - fx) * c + (pos[1] - fy) * s
                    dv = -(pos[0] - fx) * s + (pos[1] - fy) * c
                    dz = pos[2] - fz
                    # Fingers: kinematic boxes outside the gap. Contact with Coulomb friction:
                    # clay moving into a finger loses its normal velocity relative to it and
                    # part of its tangential one; clay moving away is free (no glue).
                    if ti.abs(dv) <= pad and dz >= -0.5 * pad_h and \
                            ti.abs(du) >= gap and ti.abs(du) <= gap + thick:
                        side = 1.0 if du > 0 else -1.0
                        normal = ti.Vector([-side * c, -side * s, 0.0])
                        v_f = vclose * normal + ti.Vector([0.0, 0.0, vz])
                        rel = grid_v[I] - v_f
                        vn = rel.dot(normal)
                        if vn < 0:
                            tangent = rel - vn * normal
                            t_norm = tangent.norm() + 1e-10
                            scale = ti.max(0.0, 1.0 + friction * vn / t_norm)
                            grid_v[I] = v_f + tangent * scale
                    if I[2] < floor and grid_v[I][2] < 0:         # sticky stage
                        grid_v[I] = ti.Vector.zero(ti.f32, 3)
                    for d in ti.static(range(2)):                  # domain walls
                        if (I[d] < 2 and grid_v[I][d] < 0) or \
                                (I[d] > n_grid - 3 and grid_v[I][d] > 0):
                            grid_v[I][d] = 0
                    if I[2] > n_grid - 3 and grid_v[I][2] > 0:
                        grid_v[I][2] = 0
            for p in range(n):
                base = (x[p] * inv_dx - 0.5).cast(int)
                fx_ = x[p] * inv_dx - base.cast(ti.f32)
                w = [0.5 * (1.5 - fx_) ** 2, 0.75 - (fx_ - 1) ** 2, 0.5 * (fx_ - 0.5) ** 2]
                new_v = ti.Vector.zero(ti.f32, 3)
                new_C = ti.Matrix.zero(ti.f32, 3, 3)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = off.cast(ti.f32) - fx_
                    weight = w[i][0] * w[j][1] * w[k][2]
                    g_v = grid_v[base + off]
                    new_v += weight * g_v
                    new_C += 4 * inv_dx * weight * g_v.outer_product(dpos)
                v[p], C[p] = new_v, new_C
                x[p] += dt * v[p]

        @ti.kernel
        def volume() -> ti.f32:
            total = 0.0
            for p in range(n):
                total += p_vol * F[p].determinant()
            return total

        self._substep, self._volume = substep, volume

    # --- interface -----------------------------------------------------------------------
    def reset(self, seed: int | None = None, size=None, jitter: float = 0.0) -> None:
        rng = np.random.default_rng(self.seed if seed is None else seed)
        cx, cy, nz = self.block_counts
        grid = np.stack(np.meshgrid(*[np.arange(k) for k in (cx, cy, nz)], indexing="ij"),
                        -1).reshape(-1, 3)
        pos = (grid + 0.5 + rng.uniform(-0.25, 0.25, grid.shape)) * self.spacing
        pos[:, 0] += 0.5 - cx * self.spacing / 2
        pos[:, 1] += 0.5 - cy * self.spacing / 2
        pos[:, 2] += 3 * self.dx
        self.x.from_numpy(pos.astype(np.float32))
        self.v.from_numpy(np.zeros((self.n, 3), np.float32))
        self.C.from_numpy(np.zeros((self.n, 3, 3), np.float32))
        self.F.from_numpy(np.tile(np.eye(3, dtype=np.float32), (self.n, 1, 1)))
        self.volume0 = self.volume

    @property
    def volume(self) -> float:
        return float(self._volume()) * self.DOMAIN ** 3

    def _to_sim(self, xyz):
        return (np.asarray(xyz, float) - self.origin) / self.DOMAIN

    def positions(self) -> np.ndarray:
        return self.x.to_numpy().astype(np.float64) * self.DOMAIN + self.origin

    def grasp(self, grasp) -> dict:
        g = self.cell.gripper
        x, y, z, yaw, width = np.asarray(grasp, float)
        fx, fy, fz = self._to_sim([x, y, z])
        c, s = float(np.cos(yaw)), float(np.sin(yaw))
        thick, pad = g.finger_thickness / self.DOMAIN, g.pad_width / 2 / self.DOMAIN
        pad_h = g.pad_height / self.DOMAIN
        top = float(self.x.to_numpy()[:, 2].max()) + 2 * self.dx
        gap_open, gap_closed = g.max_opening / 2 / self.DOMAIN, width / 2 / self.DOMAIN
        speed = self.finger_speed
        steps = 0

        def run(z_from, z_to, gap_from, gap_to, n_min=0):
            nonlocal steps
            dist = max(abs(z_to - z_from), abs(gap_to - gap_from))
            n = max(n_min, int(np.ceil(dist / (speed * self.dt))))
            for i in range(n):
                a = (i + 1) / max(n, 1)
                zz = z_from + (z_to - z_from) * a
                gap = gap_from + (gap_to - gap_from) * a
                vz = (z_to - z_from) / (n * self.dt) if n else 0.0
                vc = (gap_from - gap_to) / (n * self.dt) if n else 0.0
                self._substep(fx, fy, zz, c, s, gap, thick, pad, pad_h, vz, vc)
            steps += n

        run(top, fz, gap_open, gap_open)                     # descend
        run(fz, fz, gap_open, gap_closed)                    # close to width
        run(fz, fz, gap_closed, gap_closed, n_min=250)       # hold
        run(fz, fz, gap_closed, gap_open)                    # open
        run(fz, top, gap_open, gap_open)                     # retreat
        run(10.0, 10.0, gap_open, gap_open, n_min=500)       # settle (fingers away)
        return {"substeps": steps, "volume_ratio": self.volume / self.volume0}

    def occupancy(self, h: float = 0.0025):
        pts = self.positions()
        origin = np.array([self.origin[0], self.origin[1], self.cell.stage.top_z])
        ijk = np.floor((pts - origin) / h).astype(int)
        shape = (int(self.DOMAIN / h),) * 2 + (int(0.12 / h),)
        ijk = np.clip(ijk, 0, np.array(shape) - 1)
        occ = np.zeros(shape, bool)
        occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        return occ, origin, h

    def surface(self, samples_per_face: int = 2):
        occ, origin, h = self.occupancy()
        return exposed_faces(occ, origin, h, samples_per_face)

    def surface_cloud(self, n: int = 2048, seed: int = 0, with_base: bool = True):
        occ, origin, h = self.occupancy()
        return sample_surface(occ, origin, h, n, seed, with_base)
