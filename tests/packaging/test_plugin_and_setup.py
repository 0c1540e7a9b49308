"""The package is found by LeRobot as a plugin, registers cheaply, reports failures loudly, and the
set-up script finds a suitable Python on its own."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run_python(*pieces: str) -> subprocess.CompletedProcess:
    code = "\n".join(textwrap.dedent(piece) for piece in pieces)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)


@pytest.mark.slow
def test_lerobot_plugin_discovery_imports_our_distribution_and_registers_the_processor_step():
    result = run_python(
        """
        import sys
        import lerobot.configs.policies, lerobot.envs.configs, lerobot.robots.config, lerobot.teleoperators.config
        from lerobot.utils.import_utils import register_third_party_plugins
        from lerobot.processor.pipeline import ProcessorStepRegistry
        assert "torl_wrench_windows" not in ProcessorStepRegistry.list()
        before = set(sys.modules)
        register_third_party_plugins()
        assert "lerobot_policy_torl" in sys.modules, "LeRobot did not import the plugin distribution"
        print(sorted(n for n in ProcessorStepRegistry.list() if n.startswith("torl")))
        added = set(sys.modules) - before
        # lerobot's own `lerobot.policies` package imports its built-in models; ours must add none of our
        # model code and no physics engine.
        heavy = sorted(m for m in added if m == "mujoco" or (m.startswith("lerobot_torl") and ".modeling_" in m))
        print("heavy:", heavy)
        """
    )
    assert result.returncode == 0, result.stderr
    assert "torl_wrench_windows" in result.stdout
    assert "heavy: []" in result.stdout, "plugin registration must not import model or sim code"


POLICY_STEP_CHECK = """
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.processor.pipeline import ProcessorStepRegistry
    print("policy:", "torl_reference" in PreTrainedConfig.get_known_choices(),
          "tokenizer step:", "torl_tokenizer_processor" in ProcessorStepRegistry.list())
"""


@pytest.mark.slow
def test_plugin_in_a_policy_free_cli_defers_the_pi05_config_until_lerobot_policies_is_imported():
    # lerobot-teleoperate / -replay / -calibrate never import lerobot.policies (~900 modules); the plugin
    # must not make them, yet torl_reference must appear the moment anything imports that package.
    result = run_python(
        """
        import sys
        import lerobot.scripts.lerobot_teleoperate
        from lerobot.utils.import_utils import register_third_party_plugins
        register_third_party_plugins()
        assert "lerobot_policy_torl" in sys.modules
        print("policies imported by the plugin:", "lerobot.policies" in sys.modules)
        from lerobot.envs.configs import EnvConfig
        from lerobot.robots.config import RobotConfig
        print("env+robot:", "torl_latchbox" in EnvConfig.get_known_choices(), "piper_pika" in RobotConfig.get_known_choices())
        """,
        POLICY_STEP_CHECK,
        "import lerobot.policies",
        POLICY_STEP_CHECK,
    )
    assert result.returncode == 0, result.stderr
    assert "policies imported by the plugin: False" in result.stdout
    assert "env+robot: True True" in result.stdout
    before, after = result.stdout.split("policy:")[1:]
    assert "False" in before and "tokenizer step: False" in before
    assert after.strip() == "True tokenizer step: True", result.stdout
    assert "could not register" not in result.stderr


@pytest.mark.slow
def test_plugin_then_a_direct_import_of_our_config_registers_both_policy_modules():
    # The post-import hook fires while our own config module is the one importing lerobot.policies.
    result = run_python(
        """
        import lerobot_policy_torl
        from lerobot_torl.policies.torl_reference import TorlReferenceConfig
        """,
        POLICY_STEP_CHECK,
    )
    assert result.returncode == 0, result.stderr
    assert "policy: True tokenizer step: True" in result.stdout
    assert "could not register" not in result.stderr


@pytest.mark.slow
def test_plugin_after_lerobot_policies_registers_everything_at_once():
    result = run_python("import lerobot.policies, lerobot_policy_torl", POLICY_STEP_CHECK)
    assert result.returncode == 0, result.stderr
    assert "policy: True tokenizer step: True" in result.stdout


@pytest.mark.slow
def test_doctor_lists_every_registration_and_exits_0():
    result = subprocess.run(
        [Path(sys.executable).parent / "torl-doctor"], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "distribution: lerobot_policy_torl" in result.stdout
    from lerobot_torl.registry import REGISTRATION_MODULES

    for module, _ in REGISTRATION_MODULES:
        assert f"[ok  ] {module}" in result.stdout


@pytest.mark.slow
def test_doctor_reports_a_broken_registration_with_its_error():
    result = run_python(
        """
        import lerobot_torl.registry as registry
        registry.REGISTRATION_MODULES = registry.REGISTRATION_MODULES + (("lerobot_torl.does_not_exist", "a missing module"),)
        from lerobot_torl.doctor import main
        raise SystemExit(main(["--no-video"]))
        """
    )
    assert result.returncode == 1
    assert "[FAIL] lerobot_torl.does_not_exist: a missing module" in result.stdout
    assert "No module named 'lerobot_torl.does_not_exist'" in result.stdout


def test_doctor_checks_mujoco_against_the_pinned_release(monkeypatch):
    import mujoco

    from lerobot_torl.doctor import check_mujoco_version

    pinned = next(
        r.split("==")[1]
        for r in importlib.metadata.requires("lerobot_policy_torl")
        if r.startswith("mujoco==")
    )
    assert check_mujoco_version() == ("ok", f"mujoco {pinned}", "")  # the set-up installs the pinned release
    monkeypatch.setattr(mujoco, "__version__", "9.9.9")
    status, what, fix = check_mujoco_version()
    assert status == "WARN" and f"measured with mujoco {pinned}" in what and f"mujoco=={pinned}" in fix


def _fake_python(directory: Path, name: str, version: str) -> None:
    path = directory / name
    path.write_text(
        f"#!/bin/sh\nexec {sys.executable} -c 'import sys; sys.exit(0 if {version} >= (3, 12) else 1)' \"$@\"\n"
    )
    path.chmod(0o755)


def test_bootstrap_finds_python_312_or_newer_and_skips_older_ones(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_python(bin_dir, "python3.13", "(3, 11)")  # a python3.13 name that is really too old
    _fake_python(bin_dir, "python3.12", "(3, 12)")
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(tmp_path), "PYENV_ROOT": str(tmp_path / "nopyenv")}
    found = subprocess.run(
        [ROOT / "scripts" / "bootstrap.sh", "--find-python"], capture_output=True, text=True, env=env
    )
    assert found.returncode == 0 and found.stdout.strip() == str(bin_dir / "python3.12")


def test_bootstrap_fails_clearly_without_a_suitable_python(tmp_path):
    # Nothing on PATH, no pyenv, and no fixed install paths to look at: no Python can be found on any machine.
    env = {
        "PATH": "/nonexistent",
        "HOME": str(tmp_path),
        "PYENV_ROOT": str(tmp_path / "nopyenv"),
        "TORL_SYSTEM_PYTHONS": "",
    }
    result = subprocess.run(
        ["/bin/bash", ROOT / "scripts" / "bootstrap.sh"],
        capture_output=True,
        text=True,
        env={**env, "TORL_VENV": str(tmp_path / "venv")},
    )
    assert result.returncode == 1
    assert (
        "no Python >= 3.12 found" in result.stderr and "lerobot 0.6.1 needs Python >= 3.12" in result.stderr
    )
    assert not (tmp_path / "venv").exists()


def _fake_venv(tmp_path: Path, torchcodec_loads: bool) -> Path:
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    python = venv / "bin" / "python"
    python.write_text(f"#!/bin/sh\nexit {0 if torchcodec_loads else 1}\n")
    python.chmod(0o755)
    return venv


@pytest.mark.parametrize("torchcodec_loads", [False, True])
def test_bootstrap_says_in_one_line_what_to_install_when_it_cannot_install_ffmpeg(tmp_path, torchcodec_loads):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake_id = bin_dir / "id"  # not root: bootstrap must not try apt-get
    fake_id.write_text("#!/bin/sh\necho 1000\n")
    fake_id.chmod(0o755)
    env = {
        "PATH": f"{bin_dir}:/usr/bin:/bin",
        "HOME": str(tmp_path),
        "TORL_VENV": str(_fake_venv(tmp_path, torchcodec_loads)),
    }
    result = subprocess.run(
        ["/bin/bash", ROOT / "scripts" / "bootstrap.sh", "--check-ffmpeg"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert result.returncode == 0 and result.stdout == ""
    if torchcodec_loads:
        assert result.stderr == ""
        return
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert "torchcodec cannot load FFmpeg" in lines[0] and "sudo apt-get install ffmpeg" in lines[0]


def test_doctor_checks_that_dataset_videos_decode(capsys):
    from lerobot_torl import doctor

    rows = doctor.check_video_decoding()
    by_what = {what.split(":")[0]: status for status, what, _ in rows}
    assert by_what.get("video decoding with pyav") == "ok", rows
    torchcodec = [r for r in rows if r[1].startswith("torchcodec")]
    assert len(torchcodec) == 1
    if (
        torchcodec[0][0] == "ok"
    ):  # FFmpeg's libraries are installed (scripts/bootstrap.sh): torchcodec must decode too
        assert by_what.get("video decoding with torchcodec") == "ok", rows
    else:
        assert "apt-get install" in torchcodec[0][2] and "scripts/bootstrap.sh" in torchcodec[0][2]
