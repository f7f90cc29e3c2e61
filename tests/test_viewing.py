"""The viewers' files: the RViz2 config and the Foxglove layout show the markers and metrics
the nodes publish; scripts/run.sh and scripts/view.sh give the markers node the scenario's
values."""

import pytest
import math

import yaml

from tools import foxglove_layout
from tools import paths as source
from triflex_bringup import paths
from triflex_bringup.inputs import view_params
from triflex_sim.viz.markers import MARKER_IDS
from triflex_core.metrics import METRIC_NAMES

pytestmark = pytest.mark.pure

CONFIG = source.SOURCES / 'triflex_bringup' / 'config'


def test_the_rviz_config_shows_the_markers_in_world():
    config = yaml.safe_load((CONFIG / 'triflex.rviz').read_text(encoding='utf-8'))
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'world'
    display, = [d for d in manager['Displays']
                if d['Class'] == 'rviz_default_plugins/MarkerArray']
    assert display['Topic']['Value'] == '/markers' and display['Enabled']
    assert set(display['Namespaces']) == {ns for ns, _ in MARKER_IDS} | {'headings'}
    assert manager['Views']['Current']['Class'] == 'rviz_default_plugins/TopDownOrtho'


def test_the_foxglove_layout_is_current_and_plots_the_metrics():
    assert foxglove_layout.main(['--check']) == 0, 'python tools/foxglove_layout.py'
    text = (CONFIG / 'triflex.foxglove.json').read_text(encoding='utf-8')
    assert '"/markers"' in text and '"fixedFrame": "world"' in text
    for index, name in ((foxglove_layout.E1, 'e1'), (foxglove_layout.E2, 'e2'),
                        (foxglove_layout.ANGLE, 'angle_deg')):
        assert METRIC_NAMES[index] == name
        assert f'/metrics.position[{index}]' in text


def test_both_files_are_installed_with_the_package():
    share = paths.CONFIG
    for name in ('triflex.rviz', 'triflex.foxglove.json'):
        assert (share / name).read_bytes() == (CONFIG / name).read_bytes()


def test_the_markers_get_the_scenarios_distances_and_target_angle():
    assert view_params(paths.SCENARIOS / 'fig4_triangle.yaml') == {
        'markers': {'d1': 30.0, 'd2': 10.0, 'target_angle_deg': 60.0}}
    flexible = view_params(paths.SCENARIOS / 'flexible.yaml')['markers']
    assert 'target_angle_deg' not in flexible or not math.isnan(flexible['target_angle_deg'])
    assert view_params(source.ROOT / 'no-such-file.yaml') == {}


def test_docs_viewing_names_every_parameter_of_the_viewing_nodes():
    from triflex_core.specs.view import LIVE_SPECS, MARKERS_SPECS
    text = (source.ROOT / 'docs' / 'viewing.md').read_text(encoding='utf-8')
    for spec in MARKERS_SPECS + LIVE_SPECS:
        assert f'`{spec.name}`' in text, spec.name


@pytest.mark.processes
def test_view_sh_refuses_to_start_without_a_domain():
    import os
    import subprocess
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    proc = subprocess.run([str(source.ROOT / 'scripts' / 'view.sh')], env=env, text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
    assert proc.returncode == 2 and 'ROS_DOMAIN_ID' in proc.stdout
