"""Scene geometry: transforms, meshes, spheres, the Embree tracer, differentiable hits, camera."""

from .brute import brute_force_closest_hit as brute_force_closest_hit
from .camera import PerspectiveCamera as PerspectiveCamera
from .embree import Hits as Hits, RayTracer as RayTracer
from .hits import (
    SurfaceHit as SurfaceHit,
    moller_trumbore as moller_trumbore,
    sphere_hit as sphere_hit,
    surface_hit as surface_hit,
    triangle_hit as triangle_hit,
)
from .mesh import (
    TriangleMesh as TriangleMesh,
    cube as cube,
    disk as disk,
    load_mesh as load_mesh,
    merge as merge,
    rectangle as rectangle,
)
from .sphere import Spheres as Spheres, ray_sphere as ray_sphere, spheres_closest_hit as spheres_closest_hit
from .transform import (
    compose as compose,
    identity as identity,
    look_at as look_at,
    matrix as matrix,
    rotate as rotate,
    scale as scale,
    transform_normals as transform_normals,
    transform_points as transform_points,
    transform_vectors as transform_vectors,
    translate as translate,
)
