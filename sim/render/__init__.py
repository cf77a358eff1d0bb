"""Renders a person can look at, with no display: numpy point splatting to PNG frames and GIFs,
and PLY export/import of particle states.

    from crosshand.sim.render import CameraConfig, render_frame, save_png, scalar_colors
    img = render_frame([hand_pts, obj_pts, floor_grid()], ["0.6", obj_rgb, "0.85"], CameraConfig())
"""
from crosshand.sim.render.camera import CameraConfig
from crosshand.sim.render.colors import MATERIAL_PALETTE, ColorBar, RenderInputError, id_colors, resolve_colors, scalar_colors
from crosshand.sim.render.episode import fit_camera, render_episode
from crosshand.sim.render.images import gif_frame_count, read_image, render_sequence, save_png, write_gif
from crosshand.sim.render.ply import PlyError, read_ply, write_ply
from crosshand.sim.render.splat import StyleConfig, disc_offsets, floor_grid, render_frame

__all__ = [
    "CameraConfig", "StyleConfig", "ColorBar", "RenderInputError", "PlyError", "MATERIAL_PALETTE",
    "render_frame", "render_sequence", "save_png", "write_gif", "read_image", "gif_frame_count",
    "fit_camera", "render_episode", "id_colors", "scalar_colors", "resolve_colors", "floor_grid", "disc_offsets", "write_ply", "read_ply",
]
