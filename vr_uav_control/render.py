"""`vr_uav_render BAG_DIR --out FILE.gif|FILE.mp4 [--fps N] [--speed X] [--start S --end S]`:
an animation of a flight from its bag alone, for someone without ROS tools.

A matplotlib 3D view following the vehicle: the body, its arms, each rotor disc tilted by its
realized tilts (actuator_state) with its thrust arrow, the reference pose as a ghost, the
sensor ray, the look-at targets (the active one red), the wind arrow, the flown and reference
paths; the title reads the sim time and the air speed. It draws the very shapes the 3D markers
are made of (vr_uav_control.markers, through the visualizer's MarkerFeed), so a bag without a
`markers` topic renders too. Frame k shows the first tick at or after start + k * speed / fps
of sim time, for every such time before `end` (a 36 s flight at 10 fps: 360 frames). GIF via
Pillow (matplotlib's PillowWriter), MP4 via the ffmpeg that the PyPI package imageio-ffmpeg
ships (no system ffmpeg needed). A progress bar on stderr. Bad input: one sentence, exit 2.

    vr_uav_render out/latest/orchard_row_arcfc/bag --out orchard.gif --fps 10 --speed 2
"""
import argparse
import math
from pathlib import Path
import sys

import numpy as np

from vr_uav_control.add_markers import bag_namespace, recorded_parameters
from vr_uav_control.errors import ControlError
from vr_uav_control.markers import MAX_RATE_HZ, SceneConfig
from vr_uav_control.markers_ros import FEED_TOPICS, MarkerFeed
from vr_uav_msgs_py import topics
from vr_uav_msgs_py.bag import BagReader
from vr_uav_msgs_py.errors import MsgsError

PROG = 'vr_uav_render'
FORMATS = ('.gif', '.mp4')
VIEW_HALF_WIDTH_M = 0.8      # m, half the side of the view cube around the vehicle
FIGURE_SIZE_IN = (6.0, 5.0)
DPI = 80
BAR_WIDTH = 30


class RenderError(ControlError):
    """A render that cannot be made: one sentence."""


class _ShapeFeed(MarkerFeed):
    def emit(self, shapes, stamp_ns, state):
        return shapes


def frame_times_s(duration_s, fps, speed, start_s=0.0, end_s=None):
    """Sim times (s) of the frames: start + k * speed / fps, every one before end (default:
    the flight's end)."""
    fps, speed = float(fps), float(speed)
    if not (math.isfinite(fps) and fps > 0):
        raise RenderError(f'--fps {fps:g} must be a positive number of frames per second')
    if not (math.isfinite(speed) and speed > 0):
        raise RenderError(f'--speed {speed:g} must be a positive factor of sim time')
    end_s = duration_s if end_s is None else min(float(end_s), duration_s)
    if not 0.0 <= start_s < end_s:
        raise RenderError(f'--start {start_s:g} s and --end {end_s:g} s leave no frame in '
                          f'the flight of {duration_s:g} s')
    step = speed / fps
    count = math.ceil((end_s - start_s) / step - 1e-9)
    return start_s + step * np.arange(count)


def scene_frames(bag_dir, fps, speed, start_s=0.0, end_s=None):
    """(frame count, iterator of [Shape] per frame) of the bag: the frame-generation half of
    the renderer (no drawing). RenderError / MsgsError for a bag it cannot render."""
    reader = BagReader(bag_dir)
    namespace = bag_namespace(reader, bag_dir)
    names = {topics.full_name(namespace, topic): topic for topic in FEED_TOPICS}
    missing = [name for name in names if name not in reader.topics]
    if missing:
        raise RenderError(f'bag {bag_dir} lacks {", ".join(missing)}, which the view needs')
    odom = topics.full_name(namespace, topics.ODOM)
    if reader.message_counts.get(odom, 0) == 0:
        raise RenderError(f'bag {bag_dir} has no odom message, so there is no flight to show')
    stamps = [stamp for _, stamp, _ in reader.raw_messages(odom, log_time_order=False)]
    first_s, last_s = min(stamps) * 1e-9, max(stamps) * 1e-9
    # The flight ends one tick after the last stamp.
    tick_s = (last_s - first_s) / max(len(stamps) - 1, 1)
    times = frame_times_s(last_s + tick_s, fps, speed, start_s, end_s)
    setpoint, _ = recorded_parameters(reader, namespace, bag_dir)
    rate_hz = fps / speed
    if rate_hz > MAX_RATE_HZ:
        raise RenderError(f'--fps {fps:g} at --speed {speed:g} asks for {rate_hz:g} frames per '
                          f'second of sim time, above {MAX_RATE_HZ:g}')
    config = SceneConfig.from_params(setpoint, rate_hz)
    origin_ns = round(times[0] * 1e9)

    def frames():
        feed = _ShapeFeed(config, origin_ns)
        produced = 0
        status = topics.full_name(namespace, topics.SETPOINT_STATUS)
        selected = [*names, *([status] if status in reader.topics else [])]
        for name, _, data in reader.raw_messages(selected):
            if name == status:
                feed.add_status(data)
                continue
            for _, shapes in feed.add(names[name], data):
                yield shapes
                produced += 1
                if produced == len(times):
                    return

    return len(times), frames()


def _rotation(quaternion_wxyz):
    from vr_uav_sim.rotations import rotation_from_quaternion
    return rotation_from_quaternion([float(v) for v in quaternion_wxyz])


def draw(ax, shapes):
    """Draw one frame's shapes on a matplotlib 3D axes (cleared first); returns the title."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    ax.cla()
    title = ''
    centre = None
    for shape in shapes:
        color = shape.color
        points = np.array(shape.points, dtype=float).reshape(-1, 3)
        if shape.kind == 'cube':
            rotation = _rotation(shape.quaternion_wxyz)
            half = np.array(shape.scale) / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                for sz in (-1, 1)]) * half @ rotation.T + shape.position_m
            faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4],
                     [1, 3, 7, 5]]
            ax.add_collection3d(Poly3DCollection([corners[f] for f in faces],
                                                 facecolor=color, edgecolor=(0, 0, 0, 0.3)))
            if shape.ns == 'body':
                centre = np.array(shape.position_m)
        elif shape.kind == 'cylinder':
            rotation = _rotation(shape.quaternion_wxyz)
            angle = np.linspace(0, 2 * np.pi, 24, endpoint=False)
            radius = shape.scale[0] / 2
            rim = (np.outer(np.cos(angle), rotation[:, 0]) + np.outer(np.sin(angle),
                                                                        rotation[:, 1]))
            ax.add_collection3d(Poly3DCollection([rim * radius + shape.position_m],
                                                 facecolor=color, edgecolor=color[:3]))
        elif shape.kind == 'arrow' and len(points) == 2:
            start, vector = points[0], points[1] - points[0]
            if np.linalg.norm(vector) > 1e-6:
                ax.quiver(*start, *vector, color=color[:3], arrow_length_ratio=0.25,
                          linewidth=1.5)
        elif shape.kind == 'line_list' and len(points):
            for a, b in points.reshape(-1, 2, 3):
                ax.plot(*np.stack((a, b)).T, color=color[:3], linewidth=2)
        elif shape.kind == 'line_strip' and len(points) > 1:
            ax.plot(*points.T, color=color[:3], alpha=color[3], linewidth=1)
        elif shape.kind == 'sphere_list' and len(points):
            ax.scatter(*points.T, color=color[:3], s=40 * shape.scale[0] / 0.12, depthshade=False)
        elif shape.kind == 'text':
            title = shape.text
    if centre is not None:
        for setter, value in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(value - VIEW_HALF_WIDTH_M, value + VIEW_HALF_WIDTH_M)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m)')
    ax.set_title(title)
    return title


def progress(done, total, stream=None):
    """One progress-bar line on stderr, rewritten in place."""
    stream = sys.stderr if stream is None else stream
    filled = round(BAR_WIDTH * done / total) if total else BAR_WIDTH
    stream.write(f'\r{PROG}: [{"#" * filled}{"." * (BAR_WIDTH - filled)}] {done}/{total} frames')
    if done == total:
        stream.write('\n')
    stream.flush()


def writer_for(path, fps):
    """matplotlib animation writer for the file's extension (RenderError for another)."""
    from matplotlib import animation
    suffix = Path(path).suffix.lower()
    if suffix == '.gif':
        return animation.PillowWriter(fps=fps)
    if suffix == '.mp4':
        try:
            import imageio_ffmpeg
        except ImportError:
            raise RenderError('an MP4 needs the Python package imageio-ffmpeg (pip install '
                              'imageio-ffmpeg), which ships its own ffmpeg') from None
        import matplotlib
        matplotlib.rcParams['animation.ffmpeg_path'] = imageio_ffmpeg.get_ffmpeg_exe()
        return animation.FFMpegWriter(fps=fps, codec='libx264',
                                      extra_args=['-pix_fmt', 'yuv420p'])
    raise RenderError(f'--out {path} must end in {" or ".join(FORMATS)}')


def render(bag_dir, out, fps=10.0, speed=1.0, start_s=0.0, end_s=None, show_progress=True):
    """Write the animation `out`; returns the number of frames written."""
    suffix = Path(out).suffix.lower()
    if suffix not in FORMATS:
        raise RenderError(f'--out {out} must end in {" or ".join(FORMATS)}')
    count, frames = scene_frames(bag_dir, fps, speed, start_s, end_s)
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    figure = plt.figure(figsize=FIGURE_SIZE_IN, dpi=DPI)
    ax = figure.add_subplot(projection='3d')
    writer = writer_for(out, fps)
    written = 0
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(figure, str(out), DPI):
        for shapes in frames:
            draw(ax, shapes)
            writer.grab_frame()
            written += 1
            if show_progress:
                progress(written, count)
    plt.close(figure)
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('bag_dir', metavar='BAG_DIR', type=Path, help='a vr_uav bag')
    parser.add_argument('--out', required=True, type=Path, help='FILE.gif or FILE.mp4')
    parser.add_argument('--fps', type=float, default=10.0, help='frames per second (10)')
    parser.add_argument('--speed', type=float, default=1.0,
                        help='sim seconds per wall second of the animation (1)')
    parser.add_argument('--start', type=float, default=0.0, metavar='S', help='sim s (0)')
    parser.add_argument('--end', type=float, default=None, metavar='S',
                        help='sim s (default: the end of the flight)')
    args = parser.parse_args(argv)
    try:
        written = render(args.bag_dir, args.out, args.fps, args.speed, args.start, args.end)
    except (ControlError, MsgsError, ValueError) as error:
        print(f'{PROG}: {error}', file=sys.stderr)
        return 2
    print(f'{PROG}: {args.out}: {written} frames at {args.fps:g} fps')
    return 0


if __name__ == '__main__':
    sys.exit(main())
