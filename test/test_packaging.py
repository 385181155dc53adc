"""Packaging checks: package.xml, setup.py entry points, and a real colcon build/test."""

import ast
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

ENTRY_POINTS = {
    'dosc-ros': 'dosc_ros.cli:main',
    'plant_node': 'dosc_ros.nodes.plant_node:main',
    'actuator_node': 'dosc_ros.nodes.actuator_node:main',
    'controller_node': 'dosc_ros.nodes.controller_node:main',
    'mujoco_plant_node': 'dosc_ros.nodes.mujoco_plant_node:main',
}
NODE_SCRIPTS = ('plant_node', 'actuator_node', 'controller_node')


def _package_xml():
    return ET.parse(REPO / 'package.xml').getroot()


def _setup_kwargs():
    """The keyword arguments of the setup(...) call, as AST nodes."""
    tree = ast.parse((REPO / 'setup.py').read_text(), filename='setup.py')
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id == 'setup'):
            return {kw.arg: kw.value for kw in node.keywords}
    raise AssertionError('no setup(...) call in setup.py')


def _console_scripts_from_setup_py():
    entry_points = ast.literal_eval(_setup_kwargs()['entry_points'])
    scripts = {}
    for spec in entry_points['console_scripts']:
        name, target = (s.strip() for s in spec.split('=', 1))
        scripts[name] = target
    return scripts


def test_package_xml_format_name_and_depends():
    root = _package_xml()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == 'dosc_ros'
    assert root.findtext('version') == '0.1.0'
    assert root.findtext('license') == 'Apache-2.0'
    maintainer = root.find('maintainer')
    assert maintainer is not None and maintainer.get('email')
    exec_depends = {e.text for e in root.findall('exec_depend')}
    assert exec_depends >= {
        'rclpy', 'std_msgs', 'python3-numpy', 'python3-scipy',
        'python3-matplotlib', 'python3-yaml',
    }
    assert 'python3-pytest' in {e.text for e in root.findall('test_depend')}
    assert root.findtext('export/build_type') == 'ament_python'


def test_package_xml_version_matches_setup_py():
    version = ast.literal_eval(_setup_kwargs()['version'])
    assert version == _package_xml().findtext('version')


def test_setup_py_console_scripts():
    assert _console_scripts_from_setup_py() == ENTRY_POINTS


def test_installed_distribution_entry_points():
    """The editable install made by scripts/bootstrap.sh exposes the same entry points."""
    from importlib import metadata

    try:
        dist = metadata.distribution('dosc_ros')
    except metadata.PackageNotFoundError:
        pytest.skip('dosc_ros is not pip-installed (run scripts/bootstrap.sh)')
    scripts = {ep.name: ep.value for ep in dist.entry_points if ep.group == 'console_scripts'}
    assert scripts == ENTRY_POINTS


def test_ament_resource_marker_and_setup_cfg():
    assert (REPO / 'resource' / 'dosc_ros').is_file()
    cfg = (REPO / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/dosc_ros' in cfg.replace(' ', '')
    assert 'install_scripts=$base/lib/dosc_ros' in cfg.replace(' ', '')


# --------------------------------------------------------------------------- colcon

def _colcon():
    exe = shutil.which('colcon')
    if exe is None:
        # bootstrap.sh installs colcon into the venv; look next to the interpreter too.
        candidate = Path(sys.executable).parent / 'colcon'
        if candidate.exists():
            exe = str(candidate)
    if exe is None:
        pytest.skip('colcon is not on PATH '
                    '(scripts/bootstrap.sh installs colcon-common-extensions)')
    return exe


def _run(cmd, **kwargs):
    proc = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    assert proc.returncode == 0, (
        f'{" ".join(map(str, cmd))} failed ({proc.returncode})\n'
        f'--- stdout ---\n{proc.stdout[-6000:]}\n--- stderr ---\n{proc.stderr[-6000:]}'
    )
    return proc


@pytest.fixture(scope='module')
def colcon_ws(tmp_path_factory):
    """Build this repository with `colcon build` into a temporary workspace."""
    colcon = _colcon()
    ws = tmp_path_factory.mktemp('colcon_ws')
    env = dict(os.environ)
    # Keep colcon quiet and independent of the user's colcon settings / desktop.
    env.setdefault('COLCON_HOME', str(ws / 'colcon_home'))
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    _run(
        [colcon, '--log-base', str(ws / 'log'), 'build',
         '--base-paths', str(REPO),
         '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install'),
         '--packages-select', 'dosc_ros',
         '--event-handlers', 'console_direct-', 'desktop_notification-'],
        cwd=ws, env=env, timeout=600,
    )
    return colcon, ws, env


@pytest.mark.xdist_group("colcon_ws")   # one colcon build: the module fixture, one worker
@pytest.mark.slow
def test_colcon_build_installs_nodes_and_config(colcon_ws):
    _, ws, _ = colcon_ws
    prefix = ws / 'install' / 'dosc_ros'
    for script in NODE_SCRIPTS:
        path = prefix / 'lib' / 'dosc_ros' / script
        assert path.is_file(), f'missing {path}'
        assert os.access(path, os.X_OK)
    share = prefix / 'share' / 'dosc_ros'
    assert (share / 'package.xml').is_file()
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    assert (index / 'dosc_ros').is_file()
    src_yaml = sorted(p.name for p in (REPO / 'config').glob('*.yaml'))
    assert src_yaml, 'config/ holds no *.yaml file to install'
    installed_yaml = sorted(p.name for p in (share / 'config').glob('*.yaml'))
    assert installed_yaml == src_yaml
    # Every Python package of the source tree is installed (a missing __init__.py or
    # a find_packages() mistake would drop one, and with it the node entry points).
    site = list(prefix.glob('lib/python3*/site-packages'))
    assert len(site) == 1, site
    for init in (REPO / 'dosc_ros').rglob('__init__.py'):
        rel = init.relative_to(REPO)
        assert (site[0] / rel).is_file(), f'{rel} not installed'


@pytest.mark.xdist_group("colcon_ws")   # one colcon build: the module fixture, one worker
@pytest.mark.slow
def test_colcon_test_runs_pytest_on_the_built_package(colcon_ws):
    colcon, ws, env = colcon_ws
    results = ws / 'test_results'
    # Only the fast packaging checks, so colcon test does not recurse into the colcon tests.
    _run(
        [colcon, '--log-base', str(ws / 'log'), 'test',
         '--base-paths', str(REPO),
         '--build-base', str(ws / 'build'),
         '--install-base', str(ws / 'install'),
         '--test-result-base', str(results),
         '--packages-select', 'dosc_ros',
         '--event-handlers', 'console_direct-', 'desktop_notification-',
         '--return-code-on-test-failure',
         '--pytest-args', str(REPO / 'test' / 'test_packaging.py'), '-k', 'not colcon',
         '-p', 'no:cacheprovider'],
        cwd=ws, env=env, timeout=600,
    )
    junit = results / 'dosc_ros' / 'pytest.xml'
    assert junit.is_file(), f'no junit report at {junit}'
    suite = ET.parse(junit).getroot()
    if suite.tag == 'testsuites':
        suite = suite.find('testsuite')
    assert int(suite.get('tests')) >= 4
    assert int(suite.get('failures')) == 0 and int(suite.get('errors')) == 0
    proc = _run([colcon, '--log-base', str(ws / 'log'), 'test-result',
                 '--test-result-base', str(results)], cwd=ws, env=env, timeout=120)
    assert '0 errors, 0 failures' in proc.stdout
