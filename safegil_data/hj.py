"""Hamilton-Jacobi reachability for the Dubins game, with the ``hj_reachability`` library (JAX).

The game of the paper's verification: theta' = u + d, control maximizing and disturbance minimizing the
value, V(x) = min over a 2 s horizon of l(x) (backward reachable tube). The optimal disturbance is
d*_HJ = -d_bar * sign(dV/dtheta).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from safegil_data.errors import SafegilError
from safegil_data.scenes import Scene

ACCURACIES = ("low", "medium", "high", "very_high")


@dataclass(frozen=True)
class HJConfig:
    grid_shape: tuple[int, int, int] = (101, 101, 101)  # cells along px, py, theta
    horizon_s: float = 2.0  # s, the backward reachable tube's time horizon
    accuracy: str = "high"  # hj_reachability solver accuracy: low, medium, high, very_high

    def __post_init__(self) -> None:
        if len(self.grid_shape) != 3 or min(self.grid_shape) < 5:
            raise SafegilError(f"grid_shape={self.grid_shape} must be 3 sizes, each >= 5")
        if not self.horizon_s > 0:
            raise SafegilError(f"horizon_s={self.horizon_s} must be > 0 s")
        if self.accuracy not in ACCURACIES:
            raise SafegilError(f"accuracy={self.accuracy!r} must be one of {', '.join(ACCURACIES)}")

    def to_dict(self) -> dict:
        return asdict(self)


def scene_bounds(scene: Scene, pad_m: float = 2.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """The scene's bounds, or the obstacles' bounding box grown by ``pad_m`` when the file gives none."""
    if scene.bounds is not None:
        return scene.bounds
    if not scene.obstacles:
        raise SafegilError("the scene has neither bounds nor obstacles; add 'bounds' to the scene file")
    xs = [(o.x - o.radius, o.x + o.radius) for o in scene.obstacles]
    ys = [(o.y - o.radius, o.y + o.radius) for o in scene.obstacles]
    return ((min(a for a, _ in xs) - pad_m, max(b for _, b in xs) + pad_m),
            (min(a for a, _ in ys) - pad_m, max(b for _, b in ys) + pad_m))


@dataclass
class DubinsHJSolution:
    grid: object  # hj_reachability.Grid
    values: np.ndarray  # (n1, n2, n3) V at t = -horizon, meters
    grad_theta: np.ndarray  # (n1, n2, n3) dV/dtheta, m/rad
    d_bar: float  # rad/s
    solve_s: float  # wall time of the PDE solve, JIT included

    def grad_theta_at(self, states: np.ndarray, chunk: int = 65536) -> np.ndarray:
        """Multilinear interpolation of dV/dtheta at states (P, 3) -> (P,)."""
        import jax
        import jax.numpy as jnp

        interp = jax.jit(jax.vmap(self.grid.interpolate, in_axes=(None, 0)))
        field = jnp.asarray(self.grad_theta)
        out = [np.asarray(interp(field, jnp.asarray(states[i:i + chunk], dtype=jnp.float32)))
               for i in range(0, len(states), chunk)]
        return np.concatenate(out) if out else np.zeros(0, np.float32)

    def value_at(self, states: np.ndarray) -> np.ndarray:
        import jax
        import jax.numpy as jnp

        interp = jax.jit(jax.vmap(self.grid.interpolate, in_axes=(None, 0)))
        return np.asarray(interp(jnp.asarray(self.values), jnp.asarray(states, dtype=jnp.float32)))

    def disturbance_at(self, states: np.ndarray, threshold: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """d*_HJ (P,) = -d_bar * sign(dV/dtheta), 0 where |dV/dtheta| <= threshold; and the gradient (P,)."""
        grad = self.grad_theta_at(states)
        d = -self.d_bar * np.sign(grad)
        d[np.abs(grad) <= threshold] = 0.0
        return d.astype(np.float32), grad


def solve_dubins_brt(scene: Scene, *, speed: float, omega_max: float, d_bar: float,
                     config: HJConfig) -> DubinsHJSolution:
    """Backward reachable tube of the scene's cylinders for the Dubins game over ``config.horizon_s``."""
    import hj_reachability as hj
    import jax.numpy as jnp

    if not 0 <= d_bar < omega_max:
        raise SafegilError(f"d_bar={d_bar} must be in [0, omega_max={omega_max})")

    class DubinsGame(hj.ControlAndDisturbanceAffineDynamics):
        def __init__(self) -> None:
            super().__init__(control_mode="max", disturbance_mode="min",
                             control_space=hj.sets.Box(jnp.array([-omega_max]), jnp.array([omega_max])),
                             disturbance_space=hj.sets.Box(jnp.array([-d_bar]), jnp.array([d_bar])))

        def open_loop_dynamics(self, state, time):
            return jnp.array([speed * jnp.cos(state[2]), speed * jnp.sin(state[2]), 0.0])

        def control_jacobian(self, state, time):
            return jnp.array([[0.0], [0.0], [1.0]])

        def disturbance_jacobian(self, state, time):
            return jnp.array([[0.0], [0.0], [1.0]])

    (x0, x1), (y0, y1) = scene_bounds(scene)
    domain = hj.sets.Box(jnp.array([x0, y0, -math.pi]), jnp.array([x1, y1, math.pi]))
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(domain, tuple(config.grid_shape),
                                                                   periodic_dims=2)
    obstacles = scene.obstacle_array().numpy()
    positions = np.asarray(grid.states[..., :2])  # (n1, n2, n3, 2)
    dist = np.linalg.norm(positions[..., None, :] - obstacles[:, :2], axis=-1) - obstacles[:, 2]
    target = jnp.asarray(dist.min(axis=-1))  # l(x) on the grid, meters
    settings = hj.SolverSettings.with_accuracy(config.accuracy,
                                               hamiltonian_postprocessor=hj.solver.backwards_reachable_tube)
    start = time.perf_counter()
    values = hj.step(settings, DubinsGame(), grid, 0.0, target, -config.horizon_s, progress_bar=False)
    values.block_until_ready()
    solve_s = time.perf_counter() - start
    grad = grid.grad_values(values)  # (n1, n2, n3, 3)
    return DubinsHJSolution(grid, np.asarray(values), np.asarray(grad[..., 2]), float(d_bar), solve_s)
