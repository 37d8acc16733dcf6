"""MLS-MPM clay (optional dependency: taichi), the PlasticineLab model: the faithful clay.

Elasto-plastic clay: fixed-corotated elasticity with von Mises plasticity (return mapping on
the Hencky strain, as PlasticineLab), MLS-MPM transfers with quadratic B-splines. The fingers
are kinematic boxes (grid nodes inside lose the velocity into the finger, with Coulomb
friction on the rest). The stage is the cell's stage: a sticky floor over its footprint only
(``cell.yaml`` stage), so clay pushed past its edge is unsupported and sags or falls as the
model says, onto a catch floor ``BELOW`` under the stage top (the table; fusion crops it away).
The grid reaches ``LATERAL`` beyond the stage edge, so no wall shapes clay on or near the
stage. Simulation units: ``UNIT`` (0.16 m) is 1; gravity and speeds are scaled. Volume = sum
over particles of p_vol * det(F).

The schedule (``profile="fast"``, the default) simulates contact only: the finger contact acts
along the closing axis, so a descending, opening or retreating finger exerts nothing on clay at
rest; a squeeze starts with the fingers at the grasp z and at the gap where they first touch
(``contact_only``), holds, releases, settles for a few substeps and then zeroes the velocities
of the sub-millimetre elastic ringing (``quench``). The scatter (P2G) runs serially after a
parallel loop that does the return mapping, so it needs no atomics (``serial_scatter``).

The return mapping needs no SVD (``polar_plasticity``): von Mises keeps the elastic F's
deviatoric Hencky strain under yield_stress / 2 mu (1.2 %), so F is a rotation times a nearly
uniform stretch. The rotation comes from two Newton steps of the polar decomposition, the
strain from the series of log(I + E) to E^3 on the stretch, the projected stretch from the
series of exp; mathematically the SVD's return mapping (log S = V log(sig) V^T). A particle
strained past ``svd_strain`` (one hit hard within a substep) or inverted takes the SVD.

``profile="reference"`` is the full schedule (descend, close, hold, open, retreat, settle) on
the SVD, the yardstick ``sculpt-bench-clay`` compares against; what each option costs and
changes is in docs/eval/levers.md ("The MPM clay's schedule").
"""

import os
from dataclasses import dataclass, replace

import numpy as np

from sculpt_core.cell_config import CellConfig

_TAICHI_READY = False


def _ti():
    global _TAICHI_READY
    import taichi as ti
    if not _TAICHI_READY:
        # SCULPT_MPM_THREADS: a Ray worker's one thread (sculpt_sim.fanout)
        threads = int(os.environ.get("SCULPT_MPM_THREADS") or 2)
        ti.init(arch=ti.cpu, cpu_max_num_threads=threads, default_fp=ti.f32,
                log_level=ti.ERROR, offline_cache=True)
        _TAICHI_READY = True
    return ti


@dataclass(frozen=True)
class MpmConfig:
    n_grid: int = 32               # grid nodes per simulation unit (0.16 m: dx 5 mm)
    spacing: float = 0.0031        # m between particles in the fresh block
    dt: float = 4e-4               # substep, simulation seconds (CFL-bound by youngs)
    youngs: float = 2e3
    poisson: float = 0.2
    yield_stress: float = 20.0
    friction: float = 0.5
    finger_speed: float = 2.0      # simulation units per second (quasi-static: << wave speed)
    hold_steps: int = 25           # substeps at the closed width
    settle_steps: int = 50         # substeps after release (the shape is set by then)
    quench: bool = True            # end the settle at rest (v = C = 0): real clay does not ring
    contact_only: bool = True      # skip the free-space phases (see the module doc)
    serial_scatter: bool = True    # P2G without atomics
    polar_plasticity: bool = True  # rotation and Hencky strain without an SVD (module doc)
    svd_strain: float = 0.05       # deviatoric strain above which a particle takes the SVD
    block_margin: float = 0.02     # m: blocks up to this much larger than the cell's fit

    def __post_init__(self):
        for name in ("n_grid", "spacing", "dt", "youngs", "yield_stress", "finger_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"mpm option {name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.poisson < 0.5:
            raise ValueError(f"mpm option poisson must be in [0, 0.5), got {self.poisson}")


# The reference: the schedule the project's first MPM ran (13-22 s a grasp). Its free-space
# phases (open, retreat) plus a fixed 500-substep settle are ~1000 substeps after the hold.
PROFILES = {
    "reference": dict(contact_only=False, serial_scatter=False, settle_steps=500,
                      hold_steps=250, quench=False, polar_plasticity=False),
    "fast": dict(),
}


def mpm_config(profile: str = "fast", **overrides) -> MpmConfig:
    if profile not in PROFILES:
        raise ValueError(f"unknown mpm profile {profile!r}; one of {sorted(PROFILES)}")
    known = MpmConfig.__dataclass_fields__
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(f"unknown mpm option(s) {unknown}; known: {sorted(known)}")
    return replace(MpmConfig(), **{**PROFILES[profile], **overrides})


class MpmClay:
    UNIT = 0.16            # m per simulation unit (scales gravity, speeds and stiffness)
    LATERAL = 0.04         # m of grid beyond each stage edge, in x and y
    BELOW = 0.03           # m of grid under the stage top (clay falling past the edge)
    ABOVE = 0.13           # m of grid above the stage top
    WALL = 2               # grid layers at each domain face that stop outward motion

    def __init__(self, cell: CellConfig, seed: int = 0, profile: str = "fast", **options):
        ti = _ti()
        self.ti, self.cell, self.seed = ti, cell, seed
        self.cfg = cfg = mpm_config(profile, **options)
        self.profile = profile
        self.dx = 1.0 / cfg.n_grid
        dx_m = self.dx * self.UNIT
        half = np.asarray(cell.stage.half_size, float) + self.LATERAL
        below = self.WALL + int(np.ceil(self.BELOW / dx_m))       # layers under the stage top
        self.shape = (*(int(np.ceil(2 * h / dx_m)) for h in half),
                      below + int(np.ceil(self.ABOVE / dx_m)))
        self.origin = np.array([cell.stage.centre[0] - self.shape[0] * dx_m / 2,
                                cell.stage.centre[1] - self.shape[1] * dx_m / 2,
                                cell.stage.top_z - below * dx_m])
        # the stage top's footprint in simulation units: the only floor that holds clay
        lo = (np.asarray(cell.stage.centre) - cell.stage.half_size - self.origin[:2]) / self.UNIT
        hi = (np.asarray(cell.stage.centre) + cell.stage.half_size - self.origin[:2]) / self.UNIT
        self.stage_box = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), below)
        biggest = np.asarray(cell.clay.size) + cfg.block_margin
        self.capacity = int(np.prod(np.ceil(biggest / cfg.spacing) + 1))
        self.mu = cfg.youngs / (2 * (1 + cfg.poisson))
        self.la = cfg.youngs * cfg.poisson / ((1 + cfg.poisson) * (1 - 2 * cfg.poisson))
        # (no `from __future__ import annotations` here: taichi reads the kernel annotations)
        cap, ng = self.capacity, self.shape
        self.x = ti.Vector.field(3, ti.f32, cap)
        self.v = ti.Vector.field(3, ti.f32, cap)
        self.C = ti.Matrix.field(3, 3, ti.f32, cap)
        self.F = ti.Matrix.field(3, 3, ti.f32, cap)
        self.A = ti.Matrix.field(3, 3, ti.f32, cap)      # per-particle affine momentum
        self.grid_v = ti.Vector.field(3, ti.f32, ng)
        self.grid_m = ti.field(ti.f32, ng)
        self._build_kernels()
        self.reset(seed)

    # --- kernels -------------------------------------------------------------------------
    def _build_kernels(self):
        ti, cfg = self.ti, self.cfg
        dx, inv_dx, dt = self.dx, float(cfg.n_grid), cfg.dt
        mu, la, yield_stress = self.mu, self.la, cfg.yield_stress
        gravity = -9.8 / self.UNIT
        friction, serial, wall = cfg.friction, cfg.serial_scatter, self.WALL
        x_lo, x_hi, y_lo, y_hi, floor = self.stage_box
        n_x, n_y, n_z = self.shape
        x, v, C, F, A = self.x, self.v, self.C, self.F, self.A
        grid_v, grid_m = self.grid_v, self.grid_m

        @ti.func
        def weights(fx_):
            return [0.5 * (1.5 - fx_) ** 2, 0.75 - (fx_ - 1) ** 2, 0.5 * (fx_ - 0.5) ** 2]

        polar, svd_strain = cfg.polar_plasticity, cfg.svd_strain

        @ti.func
        def polar_return(p):
            """The return mapping of F[p] without an SVD (module doc): (needs SVD, R)."""
            eye = ti.Matrix.identity(ti.f32, 3)
            f = F[p]
            J = f.determinant()
            svd = J <= 1e-6
            R = eye
            if not svd:
                scale = ti.pow(J, 1.0 / 3.0)
                R = f / scale
                for _ in ti.static(range(2)):        # Newton: R <- (R + R^-T) / 2
                    R = 0.5 * (R + R.inverse().transpose())
                S = R.transpose() @ f
                E = 0.5 * (S + S.transpose()) / scale - eye
                E2 = E @ E
                log_S = E - 0.5 * E2 + (E2 @ E) / 3.0   # log(S / scale)
                dev = log_S - log_S.trace() / 3.0 * eye
                norm = dev.norm() + 1e-8
                if norm > svd_strain:
                    svd = True
                else:
                    dg = norm - yield_stress / (2 * mu)
                    if dg > 0:                        # von Mises return mapping
                        A_ = log_S - dg / norm * dev
                        A2 = A_ @ A_
                        F[p] = scale * R @ (eye + A_ + 0.5 * A2 + (A2 @ A_) / 6.0)
            return svd, R

        @ti.func
        def svd_return(p):
            """The return mapping of F[p] on its SVD (PlasticineLab's); the rotation R."""
            U, sig, V = ti.svd(F[p])
            eps = ti.Vector([ti.log(ti.max(sig[i, i], 1e-4)) for i in ti.static(range(3))])
            eps_hat = eps - eps.sum() / 3
            norm = eps_hat.norm() + 1e-8
            dg = norm - yield_stress / (2 * mu)
            if dg > 0:                                # von Mises return mapping
                eps -= dg / norm * eps_hat
                sig = ti.Matrix([[ti.exp(eps[0]), 0, 0], [0, ti.exp(eps[1]), 0],
                                 [0, 0, ti.exp(eps[2])]])
                F[p] = U @ sig @ V.transpose()
            return U @ V.transpose()

        @ti.func
        def return_mapping(p):
            """F[p] projected onto the yield surface; its rotation (fixed-corotated's R)."""
            R = ti.Matrix.identity(ti.f32, 3)
            svd = True
            if ti.static(polar):
                svd, R = polar_return(p)
            if svd:
                R = svd_return(p)
            return R

        @ti.kernel
        def project(n: ti.i32):
            """The return mapping alone, for every particle; R into A (tests compare the two
            mappings with it)."""
            for p in range(n):
                A[p] = return_mapping(p)

        @ti.kernel
        def substep(n: ti.i32, p_vol: ti.f32, fx: ti.f32, fy: ti.f32, fz: ti.f32, c: ti.f32,
                    s: ti.f32, gap: ti.f32, thick: ti.f32, pad: ti.f32, pad_h: ti.f32,
                    vz: ti.f32, vclose: ti.f32):
            p_mass = p_vol
            for I in ti.grouped(grid_m):
                grid_v[I] = ti.Vector.zero(ti.f32, 3)
                grid_m[I] = 0.0
            for p in range(n):                       # parallel: return mapping, stress
                F[p] = (ti.Matrix.identity(ti.f32, 3) + dt * C[p]) @ F[p]
                R = return_mapping(p)
                J = F[p].determinant()
                stress = 2 * mu * (F[p] - R) @ F[p].transpose() + \
                    ti.Matrix.identity(ti.f32, 3) * la * J * (J - 1)
                A[p] = (-dt * p_vol * 4 * inv_dx * inv_dx) * stress + p_mass * C[p]
            ti.loop_config(serialize=serial)
            for p in range(n):                       # scatter (serial: no atomics)
                base = (x[p] * inv_dx - 0.5).cast(int)
                fx_ = x[p] * inv_dx - base.cast(ti.f32)
                w = weights(fx_)
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    off = ti.Vector([i, j, k])
                    dpos = (off.cast(ti.f32) - fx_) * dx
                    weight = w[i][0] * w[j][1] * w[k][2]
                    grid_v[base + off] += weight * (p_mass * v[p] + A[p] @ dpos)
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
                    on_stage = pos[0] >= x_lo and pos[0] <= x_hi and \
                        pos[1] >= y_lo and pos[1] <= y_hi
                    if on_stage and I[2] < floor and grid_v[I][2] < 0:   # sticky stage
                        grid_v[I] = ti.Vector.zero(ti.f32, 3)
                    if I[0] < wall and grid_v[I][0] < 0 or \
                            I[0] >= n_x - wall and grid_v[I][0] > 0:      # domain walls
                        grid_v[I][0] = 0
                    if I[1] < wall and grid_v[I][1] < 0 or \
                            I[1] >= n_y - wall and grid_v[I][1] > 0:
                        grid_v[I][1] = 0
                    if I[2] < wall and grid_v[I][2] < 0:           # catch floor (the table)
                        grid_v[I] = ti.Vector.zero(ti.f32, 3)
                    if I[2] >= n_z - wall and grid_v[I][2] > 0:
                        grid_v[I][2] = 0
            for p in range(n):
                base = (x[p] * inv_dx - 0.5).cast(int)
                fx_ = x[p] * inv_dx - base.cast(ti.f32)
                w = weights(fx_)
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
        def volume(n: ti.i32, p_vol: ti.f32) -> ti.f32:
            total = 0.0
            for p in range(n):
                total += p_vol * F[p].determinant()
            return total

        @ti.kernel
        def quench(n: ti.i32):
            for p in range(n):
                v[p] = ti.Vector.zero(ti.f32, 3)
                C[p] = ti.Matrix.zero(ti.f32, 3, 3)

        self._substep_kernel, self._volume = substep, volume
        self._project = project
        self._quench = quench

    def _substep(self, *finger):
        self._substep_kernel(self.n, self.p_vol, *finger)

    # --- interface -----------------------------------------------------------------------
    def reset(self, seed: int | None = None, size=None, jitter: float = 0.0,
              yaw: float = 0.0, centre=None) -> None:
        """A fresh block on the stage top, centred on the stage (or at ``centre``, xy);
        ``jitter`` (m) varies its size at random and ``yaw`` (rad) turns it about z."""
        rng = np.random.default_rng(self.seed if seed is None else seed)
        size = np.asarray(size if size is not None else self.cell.clay.size, dtype=float)
        if jitter > 0:
            size = size + rng.uniform(-jitter, jitter, 3)
        spacing = self.cfg.spacing
        counts = np.maximum(1, np.round(size / spacing).astype(int))
        n = int(np.prod(counts))
        if n > self.capacity:
            raise ValueError(f"block {np.round(size, 4).tolist()} m needs {n} particles; "
                             f"this clay holds {self.capacity} (raise block_margin)")
        grid = np.stack(np.meshgrid(*[np.arange(k) for k in counts], indexing="ij"),
                        -1).reshape(-1, 3)
        local = (grid + 0.5 + rng.uniform(-0.25, 0.25, grid.shape)) * (size / counts)
        local[:, :2] -= size[:2] / 2
        c, s = np.cos(yaw), np.sin(yaw)
        world = np.column_stack([c * local[:, 0] - s * local[:, 1],
                                 s * local[:, 0] + c * local[:, 1], local[:, 2]])
        world[:, :2] += self.cell.stage.centre if centre is None else centre
        world[:, 2] += self.cell.stage.top_z
        self.n, self.p_vol = n, float(np.prod(size) / n / self.UNIT ** 3)
        self.block_size = size
        pad = self.capacity - n

        def padded(a):
            return np.concatenate([a, np.zeros((pad,) + a.shape[1:], np.float32)])

        self.x.from_numpy(padded(self._to_sim(world).astype(np.float32)))
        self.v.from_numpy(np.zeros((self.capacity, 3), np.float32))
        self.C.from_numpy(np.zeros((self.capacity, 3, 3), np.float32))
        self.F.from_numpy(np.tile(np.eye(3, dtype=np.float32), (self.capacity, 1, 1)))
        self.volume0 = self.volume
        self._surface_cache = None

    @property
    def volume(self) -> float:
        return float(self._volume(self.n, self.p_vol)) * self.UNIT ** 3

    def _to_sim(self, xyz):
        return (np.asarray(xyz, float) - self.origin) / self.UNIT

    def positions(self) -> np.ndarray:
        """(n, 3) particle positions in the base frame (m)."""
        return self.x.to_numpy()[:self.n].astype(np.float64) * self.UNIT + self.origin

    def grasp(self, grasp) -> dict:
        cfg, g = self.cfg, self.cell.gripper
        x, y, z, yaw, width = np.asarray(grasp, float)
        fx, fy, fz = self._to_sim([x, y, z])
        c, s = float(np.cos(yaw)), float(np.sin(yaw))
        thick, pad = g.finger_thickness / self.UNIT, g.pad_width / 2 / self.UNIT
        pad_h = g.pad_height / self.UNIT
        gap_open, gap_closed = g.max_opening / 2 / self.UNIT, width / 2 / self.UNIT
        speed, dt = cfg.finger_speed, cfg.dt
        self._surface_cache = None
        steps = {"approach": 0, "close": 0, "hold": 0, "release": 0, "settle": 0}

        def run(phase, z_from, z_to, gap_from, gap_to, n_min=0):
            dist = max(abs(z_to - z_from), abs(gap_to - gap_from))
            n = max(n_min, int(np.ceil(dist / (speed * dt))))
            for i in range(n):
                a = (i + 1) / max(n, 1)
                zz = z_from + (z_to - z_from) * a
                gap = gap_from + (gap_to - gap_from) * a
                vz = (z_to - z_from) / (n * dt) if n else 0.0
                vc = (gap_from - gap_to) / (n * dt) if n else 0.0
                self._substep(fx, fy, zz, c, s, gap, thick, pad, pad_h, vz, vc)
            steps[phase] += n

        if cfg.contact_only:
            gap_from = self._first_contact_gap(fx, fy, fz, c, s, gap_open, gap_closed, pad,
                                               pad_h)
            run("close", fz, fz, gap_from, gap_closed)
            run("hold", fz, fz, gap_closed, gap_closed, n_min=cfg.hold_steps)
        else:
            top = float(self.x.to_numpy()[:self.n, 2].max()) + 2 * self.dx
            run("approach", top, fz, gap_open, gap_open)
            run("close", fz, fz, gap_open, gap_closed)
            run("hold", fz, fz, gap_closed, gap_closed, n_min=cfg.hold_steps)
            run("release", fz, fz, gap_closed, gap_open)
            run("release", fz, top, gap_open, gap_open)
        settled = self._settle(thick, pad, pad_h)
        steps["settle"] = settled
        total = sum(steps.values())
        return {"substeps": total, "phases": steps, "volume_ratio": self.volume / self.volume0}

    def return_mapping(self, F) -> tuple[np.ndarray, np.ndarray]:
        """The return mapping applied to deformation gradients ``F`` (k, 3, 3): the projected
        F and its rotation. It overwrites the particles' state: a probe for a clay of its own."""
        F = np.asarray(F, np.float32)
        k = len(F)
        if k > self.capacity:
            raise ValueError(f"{k} matrices; this clay holds {self.capacity}")
        pad = np.tile(np.eye(3, dtype=np.float32), (self.capacity - k, 1, 1))
        self.F.from_numpy(np.concatenate([F, pad]))
        self._project(k)
        self._surface_cache = None
        return self.F.to_numpy()[:k], self.A.to_numpy()[:k]

    def _first_contact_gap(self, fx, fy, fz, c, s, gap_open, gap_closed, pad, pad_h) -> float:
        """The half-gap at which closing fingers first reach clay (grid support included)."""
        p = self.x.to_numpy()[:self.n]
        du = (p[:, 0] - fx) * c + (p[:, 1] - fy) * s
        dv = -(p[:, 0] - fx) * s + (p[:, 1] - fy) * c
        margin = 2 * self.dx           # a particle reaches grid nodes 1.5 dx away
        near = (np.abs(dv) <= pad + margin) & (p[:, 2] >= fz - 0.5 * pad_h - margin)
        if not near.any():
            return gap_closed
        reach = float(np.abs(du[near]).max()) + margin
        return float(np.clip(reach, gap_closed, gap_open))

    def _settle(self, thick, pad, pad_h) -> int:
        """Substeps with the fingers gone, then the clay at rest."""
        away = (10.0, 10.0, 10.0, 1.0, 0.0, 1.0, thick, pad, pad_h, 0.0, 0.0)
        for _ in range(self.cfg.settle_steps):
            self._substep(*away)
        if self.cfg.quench:
            self._quench(self.n)
        return self.cfg.settle_steps

    # --- observation -----------------------------------------------------------------------
    def _surface(self):
        """The particles' surface, computed once per state (cameras and truth share it)."""
        from .surface import particle_surface
        if self._surface_cache is None:
            self._surface_cache = particle_surface(self.positions(), self.cfg.spacing,
                                                   self.cell.stage.top_z)
        return self._surface_cache

    def surface(self, samples_per_face: int = 2):
        """Points and outward normals on the clay's surface (what the cameras see)."""
        return self._surface().faces(samples_per_face)

    def surface_cloud(self, n: int = 2048, seed: int = 0, with_base: bool = True):
        """Ground-truth observation: n points on the true surface (+ its base), sampled as
        perception samples the fused cloud."""
        return self._surface().cloud(self.cell, n, seed, with_base)
