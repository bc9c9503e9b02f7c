"""Packaging tests: the ament_python layout colcon installs, and the venv install.

These run with the virtual environment's Python (``make test``). colcon is a
pinned requirement, so a missing ``colcon`` is a failure, not a skip.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
PKG = 'catheter_control'
MARKER = Path('share', 'ament_index', 'resource_index', 'packages', PKG)

# Never copied into the colcon source space.
_IGNORED = ('.venv', '.git', 'build', 'install', 'log', '__pycache__',
            '*.egg-info', '.hypothesis', '.pytest_cache', '*.pyc')


def _env(**extra):
    """Environment for child processes: loopback-only discovery, a domain id."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    env.update(extra)
    return env


def _run(cmd, timeout, **kwargs):
    kwargs.setdefault('env', _env())
    return subprocess.run(
        [str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, timeout=timeout, **kwargs)


def _copy_sources(dest):
    """Copy the package sources (as git tracks them, plus untracked new files)."""
    files = None
    if shutil.which('git') and (REPO / '.git').exists():
        proc = subprocess.run(
            ['git', 'ls-files', '-z', '--cached', '--others', '--exclude-standard'],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        if proc.returncode == 0:
            files = [f for f in proc.stdout.decode().split('\0') if f]
    if files:
        for rel in files:
            src = REPO / rel
            if not src.is_file():  # deleted in the work tree but still in the index
                continue
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target)
    else:
        shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*_IGNORED))
    # setup.py globs these directories; they may hold no tracked file yet.
    for d in ('config', 'launch', 'resource'):
        (dest / d).mkdir(exist_ok=True)


def test_colcon_build_installs_ament_layout(tmp_path):
    colcon = BIN / 'colcon'
    assert colcon.is_file(), (
        f'{colcon} is missing: colcon-core/colcon-ros are pinned in requirements.txt')
    _copy_sources(tmp_path / 'src' / PKG)

    proc = _run([colcon, 'build', '--base-paths', 'src', '--build-base', 'build',
                 '--install-base', 'install', '--event-handlers', 'console_direct+'],
                timeout=300, cwd=tmp_path,
                env=_env(COLCON_HOME=str(tmp_path / 'colcon_home')))
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout}'

    prefix = tmp_path / 'install' / PKG
    for exe in ('catheter_model', 'catheter_demo'):
        path = prefix / 'lib' / PKG / exe
        assert path.is_file(), f'{path} not installed'
        assert os.access(path, os.X_OK), f'{path} is not executable'
    assert (prefix / MARKER).is_file()
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').is_file()
    assert (share / 'config' / 'catheter.yaml').is_file()
    assert (share / 'launch').is_dir()
    # every config/launch file of the source tree is installed
    for d in ('config', 'launch'):
        for f in (REPO / d).iterdir():
            if f.is_file():
                assert (share / d / f.name).is_file(), f'{d}/{f.name} not installed'


def test_share_directory_found_in_venv():
    env = _env()
    env.pop('AMENT_PREFIX_PATH', None)
    code = ('import catheter_control\n'
            'from ament_index_python.packages import get_package_share_directory\n'
            "print(get_package_share_directory('catheter_control'))\n")
    # run outside the repository so the *installed* package is imported
    proc = _run([sys.executable, '-c', code], timeout=60, env=env, cwd=Path(sys.prefix))
    assert proc.returncode == 0, proc.stdout
    share = Path(proc.stdout.strip().splitlines()[-1])
    assert share.is_dir(), proc.stdout
    assert (share / 'config' / 'catheter.yaml').is_file()
    assert (share / 'package.xml').is_file()


@pytest.mark.parametrize('script', ['catheter_model', 'catheter_demo'])
def test_console_scripts_on_path(script):
    exe = BIN / script
    assert exe.is_file(), f'{exe} missing: run `make venv`'
    proc = _run([exe, '--help'], timeout=120, cwd=Path(sys.prefix))
    assert proc.returncode == 0, proc.stdout


def test_launch_file_compiles_and_names_the_suite():
    """No ``launch`` package here (PyPI wheels): check the file parses, starts the launcher's nodes (its NODES),
    checks its arguments with the launcher's own ``suite_arguments`` and evaluates nothing as Python."""
    import ast

    source = (REPO / 'launch' / 'sim.launch.py').read_text()
    tree = ast.parse(source)
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    imported = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert ('catheter_control.tools.launcher', 'NODES') in imported
    assert ('catheter_control.tools.launcher', 'suite_arguments') in imported
    assert ('launch_ros.actions', 'LifecycleNode') in imported  # the managed drive
    assert 'bag_recorder' in names
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | \
        {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not {'PythonExpression', 'eval', 'exec'} & used  # arguments are text, never evaluated
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description' for n in tree.body)
