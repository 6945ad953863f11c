"""Mitsuba 3's `perspective` sensor (pinhole; box or gaussian reconstruction filter), in JAX.

In camera space the sensor looks along $+z$ with $+y$ up and $+x$ to the *left* (the
convention of [`look_at`][jaxmis.geometry.transform.look_at]). Film positions are in
$[0, 1]^2$ with $(0, 0)$ at the top-left corner; pixel `i` is row `i // width` (row 0 at the
top), column `i % width`.

The reconstruction filter is applied by *filter importance sampling*: a pixel's camera sample
is drawn with density proportional to the filter around the pixel centre (a box: uniform in
the pixel), truncated to the film, so the pixel's plain average converges to Mitsuba's
weighted (filter-normalised) image while pixels stay independent. Mitsuba's `gaussian`:
$\\max(0, e^{-x^2/2\\sigma^2} - e^{-r^2/2\\sigma^2})$ per axis, radius $r = 4\\sigma$ (default
$\\sigma = 0.5$ pixel); the offset solves the truncated CDF by bisection.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .transform import identity, look_at, matrix

__all__ = ["PerspectiveCamera", "pixel_rays"]

_FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")


@dataclasses.dataclass(frozen=True)
class PerspectiveCamera:
    """A pinhole camera.

    **Arguments:**

    - `width`, `height`: film resolution in pixels.
    - `fov`: field of view in degrees, measured along `fov_axis`.
    - `fov_axis`: `"x"`, `"y"`, `"diagonal"`, `"smaller"` or `"larger"`, as in Mitsuba.
    - `to_world`: camera-to-world 4×4 transform (default identity).
    - `gaussian_stddev`: Mitsuba's `gaussian` reconstruction filter of this standard deviation
      in pixels; `0` (default) is the box filter.
    """

    width: int
    height: int
    fov: float
    fov_axis: str = "x"
    to_world: Float[np.ndarray, "4 4"] = dataclasses.field(default_factory=identity)
    gaussian_stddev: float = 0.0

    def __post_init__(self):
        if int(self.width) < 1 or int(self.height) < 1:
            raise ValueError(f"resolution must be positive, got {self.width}x{self.height}")
        if not 0 < float(self.fov) < 180:
            raise ValueError(f"fov must lie in (0, 180) degrees, got {self.fov}")
        if self.fov_axis not in _FOV_AXES:
            raise ValueError(f"fov_axis must be one of {_FOV_AXES}, got {self.fov_axis!r}")
        if not 0 <= float(self.gaussian_stddev) < math.inf:
            raise ValueError(f"gaussian_stddev must be finite and >= 0, got "
                             f"{self.gaussian_stddev}")
        object.__setattr__(self, "gaussian_stddev", float(self.gaussian_stddev))
        m = matrix(self.to_world)
        m.setflags(write=False)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "fov", float(self.fov))
        object.__setattr__(self, "to_world", m)

    @classmethod
    def from_look_at(cls, origin, target, up, **kwargs) -> PerspectiveCamera:
        """A camera at `origin` looking at `target` (Mitsuba's `look_at`)."""
        return cls(to_world=look_at(origin, target, up), **kwargs)

    @property
    def num_pixels(self) -> int:
        return self.width * self.height

    @property
    def x_fov(self) -> float:
        """Horizontal field of view in degrees (Mitsuba's `parse_fov`)."""
        aspect = self.width / self.height
        axis = self.fov_axis
        if axis == "smaller":
            axis = "y" if aspect > 1 else "x"
        elif axis == "larger":
            axis = "x" if aspect > 1 else "y"
        half = math.radians(self.fov) / 2
        if axis == "x":
            return self.fov
        if axis == "y":
            return math.degrees(2 * math.atan(math.tan(half) * aspect))
        width = 2 * math.tan(half) / math.sqrt(1 + 1 / aspect**2)
        return math.degrees(2 * math.atan(width / 2))

    def film_rays(
        self, film: Float[ArrayLike, "K 2"]
    ) -> tuple[Float[Array, "K 3"], Float[Array, "K 3"]]:
        """Rays through film positions `film` in $[0, 1]^2$ (Mitsuba's `sample_ray` with
        `sample2 = film`).

        **Returns:** `(origins, dirs)`, `[K, 3]` each, `dirs` unit length.
        """
        film = jnp.asarray(film)
        tan_x = math.tan(math.radians(self.x_fov) / 2)
        tan_half = jnp.array([tan_x, tan_x * self.height / self.width], film.dtype)
        return _film_rays(film, jnp.asarray(self.to_world, film.dtype), tan_half)

    def kernel_params(self, dtype) -> tuple[Array, ...]:
        """`(to_world, tan_half)` arrays for [`pixel_rays`][] inside a jitted kernel, and
        `[stddev]` after them with a gaussian filter."""
        tan_x = math.tan(math.radians(self.x_fov) / 2)
        params = (jnp.asarray(self.to_world, dtype),
                  jnp.array([tan_x, tan_x * self.height / self.width], dtype))
        if self.gaussian_stddev > 0:
            params += (jnp.array([self.gaussian_stddev], dtype),)
        return params

    def generate_rays(
        self, pixel_index: Int[ArrayLike, " K"], jitter: Float[ArrayLike, "K 2"]
    ) -> tuple[Float[Array, "K 3"], Float[Array, "K 3"]]:
        """Camera rays for pixels `pixel_index` from uniform samples `jitter` in $[0, 1)^2$
        (with the box filter, the sub-pixel offsets; else mapped through the filter).

        **Returns:** `(origins, dirs)`, `[K, 3]` each, `dirs` unit length.
        """
        jitter = jnp.asarray(jitter)
        return self.film_rays(_film_positions(jnp.asarray(pixel_index), jitter, self.width,
                                              self.height, self.gaussian_stddev))


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _film_positions(pixel_index, jitter, width: int, height: int, stddev: float):
    col = (pixel_index % width).astype(jitter.dtype)
    row = (pixel_index // width).astype(jitter.dtype)
    jx, jy = jitter[:, 0], jitter[:, 1]
    if stddev > 0:
        jx, jy = _gaussian_jitter(col, row, jx, jy, width, height, jnp.asarray(stddev, jx.dtype))
    return jnp.stack([(col + jx) / width, (row + jy) / height], -1)


def _gaussian_jitter(col, row, u_x, u_y, width: int, height: int, stddev):
    """Sub-pixel positions (0.5 = the centre; may leave the pixel) drawn from Mitsuba's
    gaussian filter around the pixel centre, truncated to the film, by inverting its CDF."""
    radius = 4 * stddev
    scale = stddev * math.sqrt(2)
    bias = jnp.exp(-radius * radius / (2 * stddev * stddev))
    erf_r = jax.scipy.special.erf(radius / scale)

    def cdf(x):  # of max(0, exp(-x^2 / 2 sigma^2) - bias) on [-radius, x]
        return stddev * math.sqrt(math.pi / 2) * (jax.scipy.special.erf(x / scale) + erf_r) \
            - bias * (x + radius)

    def offset(u, centre, size):
        lo, hi = jnp.maximum(-radius, -centre), jnp.minimum(radius, size - centre)
        target = cdf(lo) + u * (cdf(hi) - cdf(lo))

        def halve(_, bounds):
            a, b = bounds
            mid = 0.5 * (a + b)
            below = cdf(mid) < target
            return jnp.where(below, mid, a), jnp.where(below, b, mid)

        a, b = jax.lax.fori_loop(0, _BISECTIONS, halve, (lo, hi))
        return 0.5 * (a + b)

    return (0.5 + offset(u_x, col + 0.5, width), 0.5 + offset(u_y, row + 0.5, height))


_BISECTIONS = 24  # of an interval of at most 8 stddev: float32 resolution


@jax.jit
def _film_rays(film, to_world, tan_half):
    x = (1 - 2 * film[:, 0]) * tan_half[0]
    y = (1 - 2 * film[:, 1]) * tan_half[1]
    d = [to_world[i, 0] * x + to_world[i, 1] * y + to_world[i, 2] for i in range(3)]
    inv = 1 / jnp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    dirs = jnp.stack([c * inv for c in d], -1)
    return jnp.broadcast_to(to_world[:3, 3], dirs.shape), dirs


def pixel_rays(width: int, height: int, params, pixel, jitter_x, jitter_y):
    """`generate_rays` per component, for use inside kernels: `params` from
    `PerspectiveCamera.kernel_params`; returns `(origin, direction)` as `(x, y, z)` tuples of
    arrays shaped like `pixel` (the same arithmetic, so the same rays)."""
    to_world, tan_half = params[:2]
    col = (pixel % width).astype(jitter_x.dtype)
    row = (pixel // width).astype(jitter_x.dtype)
    if len(params) == 3:  # a gaussian filter: jitter are the uniform samples it maps
        jitter_x, jitter_y = _gaussian_jitter(col, row, jitter_x, jitter_y, width, height,
                                              params[2][0])
    x = (1 - 2 * ((col + jitter_x) / width)) * tan_half[0]
    y = (1 - 2 * ((row + jitter_y) / height)) * tan_half[1]
    d = [to_world[i, 0] * x + to_world[i, 1] * y + to_world[i, 2] for i in range(3)]
    inv = 1 / jnp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    origin = tuple(jnp.broadcast_to(to_world[i, 3], x.shape) for i in range(3))
    return origin, tuple(c * inv for c in d)
