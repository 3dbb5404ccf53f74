"""The offscreen renderer: one moderngl context (EGL, headless; Mesa llvmpipe on a machine without a GPU).

:class:`Renderer` draws a :class:`~imflysim.camera.scene.World` as one camera sees it
(:class:`~imflysim.camera.view.CameraView`) into three targets at once: the picture
(sRGB colour for ``eo``; in-band radiance, W·m⁻²·sr⁻¹, for ``ir``), an **id buffer**
(``node index + 1`` of the vehicle a pixel shows, 0 for ground and sky — the labels
come from it, so occlusion is what the depth test decided) and the **range** of each
pixel (metres from the optical centre, 0 for the sky). Three passes, nearest first so
the depth test spares the hidden pixels' shading: the vehicles (one instanced draw per
shape), the ground (a polar grid around the camera out to the horizon, on the
terrain, curving away as the WGS-84 tangent plane does; procedural fields or the
scenario's map image) and the sky (a full-screen triangle on the far plane: a
daylight gradient and the sun's glow, or the sky's radiance by elevation).

Positions are camera-relative before they become float32, so kilometres from the
origin lose nothing. A context belongs to the thread that made it: the camera
service keeps one renderer on one thread (``service.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imflysim.camera import thermal
from imflysim.camera.meshes import Material, mesh_for
from imflysim.camera.scene import World, ground_drop_m, horizon_distance_m
from imflysim.camera.view import CameraView
from imflysim.errors import CameraUnavailable
from imflysim.schema.camera import CameraKind

_COMMON = """
#version 330
uniform bool u_ir;
uniform vec3 u_sun_dir;
uniform vec3 u_sun_rgb;
uniform vec3 u_sky_ambient_rgb;
uniform vec3 u_ground_ambient_rgb;
uniform vec3 u_horizon_rgb;
uniform vec3 u_zenith_rgb;
uniform float u_haze_per_m;
uniform float u_exposure;
uniform sampler2D u_planck;
uniform vec2 u_planck_range;
uniform float u_air_radiance;
uniform float u_env_radiance;
uniform float u_sky_radiance;
uniform float u_extinction_per_m;
uniform float u_sky_zenith_emissivity;

float planck(float t_k) {
    float x = (t_k - u_planck_range.x) / (u_planck_range.y - u_planck_range.x);
    return texture(u_planck, vec2(x, 0.5)).r;
}
vec3 tone(vec3 linear) {  // exposure, then gamma 2 (a square root: cheap on a CPU rasteriser)
    return sqrt(vec3(1.0) - exp(-linear * u_exposure));
}
vec4 eo_surface(vec3 albedo, vec3 n, float dist) {
    vec3 light = u_sun_rgb * max(dot(n, u_sun_dir), 0.0) + u_sky_ambient_rgb * (0.5 + 0.5 * n.z)
               + u_ground_ambient_rgb * (0.5 - 0.5 * n.z);
    float f = exp(-dist * u_haze_per_m);
    return vec4(tone(albedo * light * f + u_horizon_rgb * (1.0 - f)), 1.0);
}
vec4 ir_surface(float t_k, float emissivity, float env_radiance, float dist) {
    float l = emissivity * planck(t_k) + (1.0 - emissivity) * env_radiance;
    float tau = exp(-dist * u_extinction_per_m);
    return vec4(tau * l + (1.0 - tau) * u_air_radiance, 0.0, 0.0, 1.0);
}
"""

_SKY_VS = """
#version 330
in vec2 in_ndc;
out vec2 v_ndc;
void main() { v_ndc = in_ndc; gl_Position = vec4(in_ndc, 1.0, 1.0); }  // on the far plane: only where nothing is
"""

_SKY_FS = (
    _COMMON
    + """
uniform mat4 u_inv_view_proj;
in vec2 v_ndc;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_id;
layout(location = 2) out float out_range;
void main() {
    vec4 far = u_inv_view_proj * vec4(v_ndc, 1.0, 1.0);
    vec3 d = normalize(far.xyz / far.w);
    out_id = 0.0;
    out_range = 0.0;
    if (u_ir) {
        float s = max(d.z, 1e-3);
        float e = 1.0 - pow(1.0 - u_sky_zenith_emissivity, 1.0 / s);
        out_color = vec4(e * u_air_radiance, 0.0, 0.0, 1.0);
        return;
    }
    float up = clamp(d.z, 0.0, 1.0);
    vec3 sky = mix(u_horizon_rgb, u_zenith_rgb, sqrt(up));
    float c = max(dot(d, u_sun_dir), 0.0);
    float c2 = c * c, c4 = c2 * c2;
    sky += u_sun_rgb * (0.25 * c4 * c4 + 40.0 * exp(2000.0 * (c - 1.0)));  // glow and the sun's disc
    if (d.z < 0.0) sky = u_horizon_rgb * 0.8;
    out_color = vec4(tone(sky), 1.0);
}
"""
)

_GROUND_VS = """
#version 330
uniform mat4 u_view_proj;
uniform vec2 u_camera_en;
in vec3 in_pos;
out vec3 v_rel;
out vec2 v_world_en;
void main() {
    v_rel = in_pos;
    v_world_en = in_pos.xy + u_camera_en;
    gl_Position = u_view_proj * vec4(in_pos, 1.0);
}
"""

_GROUND_FS = (
    _COMMON
    + """
uniform bool u_has_map;
uniform sampler2D u_map;
uniform vec2 u_map_size_m;
uniform float u_ground_k;
uniform float u_ground_k_per_albedo;
uniform float u_ground_albedo_ref;
uniform float u_ground_emissivity;
in vec3 v_rel;
in vec2 v_world_en;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_id;
layout(location = 2) out float out_range;

float hash(vec2 p) {  // an integer hash (cheaper than sin on a CPU rasteriser)
    uvec2 q = uvec2(ivec2(p)) * uvec2(1597334677u, 3812015801u);
    uint n = (q.x ^ q.y) * 1597334677u;
    return float(n >> 8) * (1.0 / 16777216.0);
}
float value_noise(vec2 p) {
    vec2 i = floor(p), f = fract(p);
    vec2 u = f * f * (3.0 - 2.0 * f);
    return mix(mix(hash(i), hash(i + vec2(1, 0)), u.x), mix(hash(i + vec2(0, 1)), hash(i + vec2(1, 1)), u.x), u.y);
}
vec3 fields(vec2 p, float dist) {
    float h = hash(floor(p / 90.0));
    vec3 c = h < 0.25 ? vec3(0.10, 0.20, 0.05) : (h < 0.5 ? vec3(0.16, 0.24, 0.07)
           : (h < 0.75 ? vec3(0.30, 0.26, 0.12) : vec3(0.06, 0.13, 0.04)));
    c *= 0.85 + 0.3 * value_noise(p / 6.0);
    vec2 road = abs(fract(p / 800.0 + 0.5) - 0.5) * 800.0;
    if (min(road.x, road.y) < 3.0) c = vec3(0.18, 0.18, 0.18);
    vec3 mean = vec3(0.14, 0.20, 0.07);
    return mix(c, mean, smoothstep(1500.0, 12000.0, dist));
}
void main() {
    float dist = length(v_rel);
    vec3 albedo = fields(v_world_en, dist);
    if (u_has_map) {
        vec2 uv = vec2(v_world_en.x / u_map_size_m.x + 0.5, 0.5 - v_world_en.y / u_map_size_m.y);
        if (uv.x >= 0.0 && uv.x <= 1.0 && uv.y >= 0.0 && uv.y <= 1.0) {
            vec3 m = texture(u_map, uv).rgb;
            albedo = m * m;
        }
    }
    out_id = 0.0;
    out_range = dist;
    if (u_ir) {
        float a = dot(albedo, vec3(0.3, 0.59, 0.11));
        float t = u_ground_k + u_ground_k_per_albedo * (a - u_ground_albedo_ref);
        out_color = ir_surface(t, u_ground_emissivity, u_sky_radiance, dist);
    } else {
        out_color = eo_surface(albedo, vec3(0.0, 0.0, 1.0), dist);
    }
}
"""
)

_VEHICLE_VS = """
#version 330
uniform mat4 u_view_proj;
in vec3 in_pos;
in vec3 in_normal;
in float in_material;
in float in_slot;
in vec4 i_row0;
in vec4 i_row1;
in vec4 i_row2;
in vec3 i_color;
in float i_id;
in vec4 i_motor_k;
in vec2 i_airframe_prop_k;
out vec3 v_rel;
out vec3 v_normal;
out vec3 v_albedo;
flat out float v_id;
flat out float v_temp_k;
flat out float v_material;
void main() {
    vec4 p = vec4(in_pos, 1.0);
    vec3 rel = vec3(dot(i_row0, p), dot(i_row1, p), dot(i_row2, p));
    v_rel = rel;
    v_normal = normalize(vec3(dot(i_row0.xyz, in_normal), dot(i_row1.xyz, in_normal), dot(i_row2.xyz, in_normal)));
    int m = int(in_material + 0.5);
    v_material = float(m);
    v_albedo = m == 0 ? i_color : (m == 1 ? vec3(0.05) : vec3(0.03));
    int slot = clamp(int(in_slot + 0.5), 0, 3);
    v_temp_k = m == 0 ? i_airframe_prop_k.x : (m == 1 ? i_motor_k[slot] : i_airframe_prop_k.y);
    v_id = i_id;
    gl_Position = u_view_proj * vec4(rel, 1.0);
}
"""

_VEHICLE_FS = (
    _COMMON
    + """
uniform vec3 u_emissivity;
in vec3 v_rel;
in vec3 v_normal;
in vec3 v_albedo;
flat in float v_id;
flat in float v_temp_k;
flat in float v_material;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_id;
layout(location = 2) out float out_range;
void main() {
    float dist = length(v_rel);
    vec3 n = normalize(v_normal);
    if (dot(n, v_rel) > 0.0) n = -n;  // thin parts are seen from both sides
    out_id = v_id;
    out_range = dist;
    if (u_ir) {
        int m = int(v_material + 0.5);
        out_color = ir_surface(v_temp_k, u_emissivity[m], u_env_radiance, dist);
    } else {
        out_color = eo_surface(v_albedo, n, dist);
    }
}
"""
)

_INSTANCE_FLOATS = 22
GROUND_RINGS = 56
GROUND_SECTORS = 96


@dataclass(frozen=True, eq=False)
class RawFrame:
    """What the GPU drew, rows top to bottom."""

    picture: np.ndarray
    """EO: (H, W, 3) uint8 sRGB; IR: (H, W) float32 radiance."""
    ids: np.ndarray
    """(H, W) int32: node index + 1, 0 for ground and sky."""
    range_m: np.ndarray
    """(H, W) float32 distance from the optical centre, 0 for the sky."""


def _daylight(world: World) -> dict[str, object]:
    """EO lighting uniforms from the sun's elevation (sun, sky and ground light; haze)."""
    sun = world.sun
    el = sun.elevation_deg
    day = float(np.clip((el + 6.0) / 16.0, 0.0, 1.0))  # civil twilight (−6°) to full day (10°)
    am = min(38.0, 1.0 / max(math.sin(math.radians(max(el, 0.5))), 1e-3))
    redden = np.exp(-np.array([0.05, 0.11, 0.25]) * am)
    sun_rgb = (sun.direct_normal_wpm2 / 1000.0) * redden / redden.max() * 1.6
    zenith = np.array([0.10, 0.22, 0.60]) * day + np.array([0.002, 0.003, 0.008]) * (1 - day)
    horizon = np.array([0.55, 0.62, 0.75]) * day + np.array([0.004, 0.005, 0.010]) * (1 - day)
    dusk = float(np.clip(1.0 - abs(el - 2.0) / 10.0, 0.0, 1.0))
    horizon = horizon * (1 - 0.5 * dusk) + np.array([0.6, 0.35, 0.2]) * 0.5 * dusk * day
    ambient = 0.6 * zenith + 0.4 * horizon
    ground = 0.15 * (sun_rgb * max(math.sin(math.radians(el)), 0.0) + ambient)
    return {
        "u_sun_dir": tuple(float(v) for v in sun.direction_enu),
        "u_sun_rgb": tuple(sun_rgb),
        "u_sky_ambient_rgb": tuple(ambient),
        "u_ground_ambient_rgb": tuple(ground),
        "u_horizon_rgb": tuple(horizon),
        "u_zenith_rgb": tuple(zenith),
        "u_haze_per_m": 3.912 / 30_000.0,
        "u_exposure": 1.4,
    }


class Renderer:
    """An EGL context with the camera's programs; :meth:`render` draws one view of a world."""

    def __init__(self):
        try:
            import moderngl
        except ImportError as exc:
            raise CameraUnavailable(f"the camera needs moderngl ({exc}); `make setup` installs it") from exc
        try:
            self.ctx = moderngl.create_context(standalone=True, backend="egl")
        except Exception as exc:
            raise CameraUnavailable(
                f"no headless OpenGL 3.3 context (EGL): {exc}. On Debian/Ubuntu install libegl1 libgl1 libegl-mesa0 "
                "libgl1-mesa-dri (docs/camera.md)"
            ) from exc
        self.moderngl = moderngl
        ctx = self.ctx
        self.renderer_name = ctx.info.get("GL_RENDERER", "?")
        self.sky = ctx.program(vertex_shader=_SKY_VS, fragment_shader=_SKY_FS)
        self.ground = ctx.program(vertex_shader=_GROUND_VS, fragment_shader=_GROUND_FS)
        self.vehicle = ctx.program(vertex_shader=_VEHICLE_VS, fragment_shader=_VEHICLE_FS)
        tri = np.array([-1.0, -1.0, 3.0, -1.0, -1.0, 3.0], dtype="f4")
        self._sky_vao = ctx.vertex_array(self.sky, [(ctx.buffer(tri.tobytes()), "2f", "in_ndc")])
        self._ground_index = ctx.buffer(self._ground_indices().tobytes())
        self._ground_vbo = ctx.buffer(reserve=(GROUND_RINGS * GROUND_SECTORS + 1) * 12)
        self._ground_vao = ctx.vertex_array(self.ground, [(self._ground_vbo, "3f", "in_pos")], self._ground_index)
        self._ground_unit = self._ground_unit_grid()
        self._meshes: dict[tuple[str, float], tuple[object, object, object, int]] = {}
        self._targets: dict[tuple[int, int, CameraKind], tuple[object, ...]] = {}
        self._planck: dict[tuple[float, float], object] = {}
        self._map_key: object = None
        self._map_texture = ctx.texture((1, 1), 3, bytes(3))

    def close(self) -> None:
        self.ctx.release()

    # -- static geometry ---------------------------------------------------------------------------
    @staticmethod
    def _ground_indices() -> np.ndarray:
        rings, sectors = GROUND_RINGS, GROUND_SECTORS
        out = []
        for s in range(sectors):  # the centre fan
            out += [0, 1 + s, 1 + (s + 1) % sectors]
        for r in range(rings - 1):
            a, b = 1 + r * sectors, 1 + (r + 1) * sectors
            for s in range(sectors):
                s1 = (s + 1) % sectors
                out += [a + s, b + s, b + s1, a + s, b + s1, a + s1]
        return np.array(out, dtype="i4")

    @staticmethod
    def _ground_unit_grid() -> tuple[np.ndarray, np.ndarray]:
        """Unit ring radii (geometric: fine near the camera) and sector directions."""
        radii = np.geomspace(1e-4, 1.0, GROUND_RINGS)
        angles = np.linspace(0.0, 2 * math.pi, GROUND_SECTORS, endpoint=False)
        return radii, np.stack([np.cos(angles), np.sin(angles)], axis=1)

    def _ground_vertices(self, view: CameraView, world: World) -> np.ndarray:
        height = view.position_enu_m[2] + world.origin_alt_m - world.terrain_alt_m
        extent = min(view.max_range_m, 1.2 * horizon_distance_m(height) + 2000.0)
        radii, dirs = self._ground_unit
        ring = (radii[:, None, None] * extent * dirs[None, :, :]).reshape(-1, 2)
        rel = np.concatenate([np.zeros((1, 2)), ring])  # camera-relative east, north
        east = rel[:, 0] + view.position_enu_m[0]
        north = rel[:, 1] + view.position_enu_m[1]
        up = world.terrain.height_amsl_m(east, north) - world.origin_alt_m - ground_drop_m(east, north)
        return np.column_stack([rel, up - view.position_enu_m[2]]).astype("f4")

    def _mesh(self, vehicle_type: str, span_m: float):
        key = (vehicle_type, round(float(span_m), 4))
        if key not in self._meshes:
            mesh = mesh_for(vehicle_type, key[1])
            vbo = self.ctx.buffer(mesh.vertices.tobytes())
            ibo = self.ctx.buffer(reserve=_INSTANCE_FLOATS * 4 * 16, dynamic=True)
            vao = self.ctx.vertex_array(
                self.vehicle,
                [
                    (vbo, "3f 3f 1f 1f", "in_pos", "in_normal", "in_material", "in_slot"),
                    (
                        ibo,
                        "4f 4f 4f 3f 1f 4f 2f/i",
                        "i_row0",
                        "i_row1",
                        "i_row2",
                        "i_color",
                        "i_id",
                        "i_motor_k",
                        "i_airframe_prop_k",
                    ),
                ],
            )
            self._meshes[key] = (vbo, ibo, vao, len(mesh.vertices))
        return self._meshes[key]

    def _target(self, view: CameraView, kind: CameraKind):
        key = (view.width_px, view.height_px, kind)
        if key not in self._targets:
            size = (view.width_px, view.height_px)
            ctx = self.ctx
            picture = ctx.texture(size, 4) if kind is CameraKind.EO else ctx.texture(size, 1, dtype="f4")
            ids = ctx.texture(size, 1, dtype="f4")
            rng = ctx.texture(size, 1, dtype="f4")
            depth = ctx.depth_texture(size)
            fbo = ctx.framebuffer(color_attachments=[picture, ids, rng], depth_attachment=depth)
            self._targets[key] = (fbo, picture, ids, rng, depth)
        return self._targets[key]

    def _planck_texture(self, band_um: tuple[float, float]):
        if band_um not in self._planck:
            _, radiance = thermal.band_table(band_um)
            tex = self.ctx.texture((len(radiance), 1), 1, radiance.astype("f4").tobytes(), dtype="f4")
            tex.filter = (self.moderngl.LINEAR, self.moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._planck[band_um] = tex
        return self._planck[band_um]

    def _map(self, world: World):
        if world.map is not None and self._map_key is not world.map:
            rgb = np.ascontiguousarray(world.map.rgb)
            self._map_texture.release()
            self._map_texture = self.ctx.texture((rgb.shape[1], rgb.shape[0]), 3, rgb.tobytes())
            self._map_texture.build_mipmaps()
            self._map_texture.filter = (self.moderngl.LINEAR_MIPMAP_LINEAR, self.moderngl.LINEAR)
            self._map_texture.repeat_x = self._map_texture.repeat_y = False
            self._map_key = world.map
        return self._map_texture

    # -- drawing -------------------------------------------------------------------------------------
    def _set(self, program, values: dict[str, object]) -> None:
        for name, value in values.items():
            if name in program:
                program[name].value = value

    def render(
        self,
        view: CameraView,
        world: World,
        kind: CameraKind,
        exclude_index: int | None = None,
        band_um: tuple[float, float] = (7.5, 13.5),
    ) -> RawFrame:
        """Draw ``world`` as ``view`` sees it; ``exclude_index`` is the camera's own vehicle (not drawn)."""
        ctx, mgl = self.ctx, self.moderngl
        fbo, picture, ids, rng, _ = self._target(view, kind)
        fbo.use()
        ctx.viewport = (0, 0, view.width_px, view.height_px)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        view_m = view.view_matrix()
        proj = view.projection_matrix()
        view_proj = proj @ view_m
        uniforms = self._uniforms(world, kind, band_um)
        uniforms["u_view_proj"] = tuple(view_proj.T.astype("f4").ravel())
        uniforms["u_inv_view_proj"] = tuple(np.linalg.inv(view_proj).T.astype("f4").ravel())
        uniforms["u_camera_en"] = (float(view.position_enu_m[0]), float(view.position_enu_m[1]))
        planck = self._planck_texture((band_um[0], band_um[1]))
        planck.use(location=0)
        self._map(world).use(location=1)
        uniforms["u_planck"], uniforms["u_map"] = 0, 1
        for program in (self.sky, self.ground, self.vehicle):
            self._set(program, uniforms)

        # nearest first, so the depth test rejects hidden fragments before their shaders run (llvmpipe is a CPU)
        ctx.disable(mgl.CULL_FACE)
        ctx.enable(mgl.DEPTH_TEST)
        ctx.depth_func = "<="
        self._draw_vehicles(view, world, exclude_index)
        self._ground_vbo.write(self._ground_vertices(view, world).tobytes())
        self._ground_vao.render(mgl.TRIANGLES)
        ctx.depth_mask = False
        self._sky_vao.render(mgl.TRIANGLES)
        ctx.depth_mask = True

        h, w = view.height_px, view.width_px
        pic: np.ndarray
        if kind is CameraKind.EO:
            pic = np.frombuffer(fbo.read(components=3, attachment=0), dtype=np.uint8).reshape(h, w, 3)
        else:
            pic = np.frombuffer(fbo.read(components=1, attachment=0, dtype="f4"), dtype=np.float32).reshape(h, w)
        id_buf = np.frombuffer(fbo.read(components=1, attachment=1, dtype="f4"), dtype=np.float32).reshape(h, w)
        range_m = np.frombuffer(fbo.read(components=1, attachment=2, dtype="f4"), dtype=np.float32).reshape(h, w)
        return RawFrame(
            picture=pic[::-1].copy(), ids=np.rint(id_buf[::-1]).astype(np.int32), range_m=range_m[::-1].copy()
        )

    def _uniforms(self, world: World, kind: CameraKind, band_um: tuple[float, float]) -> dict[str, object]:
        heat = world.heat
        sky_k = heat.sky_effective_k
        env_k = (0.5 * sky_k**4 + 0.5 * heat.ground_k**4) ** 0.25
        radiance = lambda t: float(thermal.band_radiance(t, band_um))  # noqa: E731
        out: dict[str, object] = {
            "u_ir": kind is CameraKind.IR,
            "u_planck_range": (thermal.TABLE_MIN_K, thermal.TABLE_MAX_K),
            "u_air_radiance": radiance(heat.air_ground_k),
            "u_sky_radiance": radiance(sky_k),
            "u_env_radiance": radiance(env_k),
            "u_extinction_per_m": thermal.LWIR_EXTINCTION_PER_M,
            "u_sky_zenith_emissivity": float(heat.sky_zenith_emissivity),
            "u_ground_k": float(heat.ground_k),
            "u_ground_k_per_albedo": float(heat.ground_k_per_albedo),
            "u_ground_albedo_ref": thermal.GROUND_ALBEDO,
            "u_ground_emissivity": thermal.GROUND_EMISSIVITY,
            "u_emissivity": (thermal.AIRFRAME_EMISSIVITY, thermal.ENGINE_EMISSIVITY, thermal.PROPELLER_EMISSIVITY),
            "u_has_map": world.map is not None,
            "u_map_size_m": (world.map.width_m, world.map.height_m) if world.map is not None else (1.0, 1.0),
        }
        out.update(_daylight(world))
        assert [m.value for m in Material] == [0, 1, 2]  # u_emissivity's order
        return out

    def _draw_vehicles(self, view: CameraView, world: World, exclude_index: int | None) -> None:
        v = world.vehicles
        n = len(v.index)
        if n == 0:
            return
        keep = np.ones(n, dtype=bool)
        if exclude_index is not None:
            keep[exclude_index] = False
        rel = v.position_enu_m - view.position_enu_m
        keep &= np.linalg.norm(rel, axis=1) < view.max_range_m + v.span_m
        types = np.array(v.vehicle_type)
        spans = np.round(v.span_m, 4)
        rows = np.zeros((n, _INSTANCE_FLOATS), dtype=np.float64)
        rows[:, 0:3], rows[:, 3] = v.rotation_enu_from_frd[:, 0, :], rel[:, 0]
        rows[:, 4:7], rows[:, 7] = v.rotation_enu_from_frd[:, 1, :], rel[:, 1]
        rows[:, 8:11], rows[:, 11] = v.rotation_enu_from_frd[:, 2, :], rel[:, 2]
        rows[:, 12:15] = v.color_rgb
        rows[:, 15] = v.index + 1
        rows[:, 16:20] = v.motor_k
        rows[:, 20] = v.airframe_k
        rows[:, 21] = v.propeller_k
        for key in sorted({(t, s) for t, s, k in zip(types, spans, keep) if k}):
            sel = keep & (types == key[0]) & (spans == key[1])
            _, ibo, vao, count = self._mesh(*key)
            data = rows[sel].astype("f4").tobytes()
            if len(data) > ibo.size:
                ibo.orphan(len(data) * 2)
            ibo.write(data)
            vao.render(self.moderngl.TRIANGLES, vertices=count, instances=int(sel.sum()))
