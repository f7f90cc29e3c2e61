"""Write the Foxglove layout of a triflex run (built with foxglove-sdk's layout types).

    python tools/foxglove_layout.py            # rewrite ros_ws/src/triflex_bringup/config/...
    python tools/foxglove_layout.py --check    # exit 1 if the file is not current

The layout (docs/viewing.md): a 3D panel with the markers (``/markers``, frame ``world``,
seen from above) beside two plots of ``/metrics`` (the distance errors e1, e2 in m, the
inter-angle in deg) and the newest ``/diagnostics``.  tests/test_viewing.py runs the check.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / 'ros_ws' / 'src' / 'triflex_bringup' / 'config' / 'triflex.foxglove.json'

#: The channels of ``metrics`` (triflex_core.metrics.METRIC_NAMES): index in ``position``.
E1, E2, ANGLE = 0, 1, 4


def layout():
    """Return the layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl
    three_d = fl.ThreeDeePanel(title='formation (world frame)', config=fl.ThreeDeeConfig(
        follow_tf='world', fixed_frame='world', follow_mode='follow-none',
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=80.0, phi=0.0,
                                            target=(0.0, 5.0, 0.0)),
        topics={'/markers': fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    errors = fl.PlotPanel(title='distance errors [m]', config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f'/metrics.position[{E1}]', label='e1 = |z1| - d1 [m]'),
        fl.PlotSeries(value=f'/metrics.position[{E2}]', label='e2 = |z2| - d2 [m]')],
        show_legend=True))
    angle = fl.PlotPanel(title='inter-angle [deg]', config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f'/metrics.position[{ANGLE}]', label='angle z1 to z2 [deg]')],
        show_legend=True))
    diagnostics = fl.RawMessagesPanel(title='diagnostics', config=fl.RawMessagesConfig(
        topic_path='/diagnostics'))
    right = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(content=errors), fl.SplitItem(content=angle),
        fl.SplitItem(content=diagnostics)])
    return fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=1.6, content=three_d), fl.SplitItem(content=right)]))


def render() -> str:
    """Return the file's text: the layout's JSON, indented."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + '\n'


def main(argv=None) -> int:
    """Write the layout, or with ``--check`` say whether the file is current."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--check', action='store_true',
                        help=f'exit 1 if {OUT.relative_to(ROOT)} is not current')
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = OUT.is_file() and OUT.read_text(encoding='utf-8') == text
        if not current:
            print(f'{OUT.relative_to(ROOT)} is not current: python tools/foxglove_layout.py',
                  file=sys.stderr)
        return 0 if current else 1
    OUT.write_text(text, encoding='utf-8')
    print(OUT)
    return 0


if __name__ == '__main__':
    sys.exit(main())
