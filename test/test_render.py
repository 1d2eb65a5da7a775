"""vr_uav_render: frames of a bag at --fps of --speed-scaled sim time, GIF/MP4, bad input.

The 360 frames of a 36 s orchard bag at 10 fps are counted through scene_frames (the frame
generation: every frame's shapes built, none drawn), since drawing and encoding 360 frames
takes minutes here; a short GIF is drawn and encoded and its frames counted with Pillow.
"""
from PIL import Image, ImageSequence
import pytest

from vr_uav_control import render
from vr_uav_control.offline import resolve_parameters, run, run_arguments
from vr_uav_msgs_py import conversions as conv
from vr_uav_msgs_py.bag import BagWriter


@pytest.fixture(scope='module')
def orchard_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('render') / 'orchard'
    run(resolve_parameters(run_arguments('orchard_row', out)), out)
    return out / 'bag'


def test_a_36_s_orchard_bag_at_10_fps_gives_360_frames(orchard_bag):
    count, frames = render.scene_frames(orchard_bag, fps=10, speed=1)
    shapes = list(frames)
    assert count == len(shapes) == 360
    readouts = [next(s.text for s in frame if s.kind == 'text') for frame in shapes]
    assert readouts[0].startswith('t = 0.00 s') and readouts[-1].startswith('t = 35.90 s')
    count, frames = render.scene_frames(orchard_bag, fps=10, speed=2, start_s=4.0, end_s=8.0)
    assert count == len(list(frames)) == 20
    readouts = [next(s.text for s in frame if s.kind == 'text') for frame in
                render.scene_frames(orchard_bag, fps=4, speed=1, start_s=1.1, end_s=2.1)[1]]
    assert [text.split(' s')[0] for text in readouts] == [
        't = 1.10', 't = 1.35', 't = 1.60', 't = 1.85']


def test_a_short_gif_is_drawn_and_encoded(orchard_bag, tmp_path, capsys):
    out = tmp_path / 'clip.gif'
    assert render.main([str(orchard_bag), '--out', str(out), '--fps', '10', '--start', '5',
                        '--end', '5.5']) == 0
    with Image.open(out) as image:
        assert sum(1 for _ in ImageSequence.Iterator(image)) == 5
    captured = capsys.readouterr()
    assert '5/5 frames' in captured.err and '5 frames at 10 fps' in captured.out


def test_bad_input_is_one_sentence_and_exit_2(orchard_bag, tmp_path, capsys):
    no_odom = tmp_path / 'no_odom'
    with BagWriter(no_odom) as bag:
        bag.write_msg('/clock', conv.clock_to_msg(0), 0)
    cases = {
        'not a bag': [str(tmp_path), '--out', str(tmp_path / 'a.gif')],
        'no odom': [str(no_odom), '--out', str(tmp_path / 'b.gif')],
        'extension': [str(orchard_bag), '--out', str(tmp_path / 'c.avi')],
        'fps': [str(orchard_bag), '--out', str(tmp_path / 'd.gif'), '--fps', '0'],
        'window': [str(orchard_bag), '--out', str(tmp_path / 'e.gif'), '--start', '40'],
    }
    for name, argv in cases.items():
        assert render.main(argv) == 2, name
        error = capsys.readouterr().err.strip()
        assert error.startswith('vr_uav_render: ') and '\n' not in error, (name, error)
    assert not any(path.suffix in ('.gif', '.avi') for path in tmp_path.iterdir())


def test_frame_times_through_the_limits():
    assert len(render.frame_times_s(36.0, 10, 1)) == 360
    assert len(render.frame_times_s(36.0, 10, 1, 0.0, 35.95)) == 360
    assert len(render.frame_times_s(36.0, 10, 1, 0.0, 35.9)) == 359
    assert len(render.frame_times_s(36.0, 10, 1, 0.0, 35.9000001)) == 360
    for fps, speed in ((0, 1), (-1, 1), (10, 0), (float('nan'), 1)):
        with pytest.raises(render.RenderError):
            render.frame_times_s(36.0, fps, speed)
