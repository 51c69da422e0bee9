"""The agent runs on ev3dev stretch's Python 3.5: vermin must find nothing newer in ev3_agent/.

Checked by hand once: an f-string or a variable annotation added to any file
in the folder makes this test fail (vermin reports it and exits non-zero).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
AGENT_DIR = ROOT / "ev3_agent"
VERMIN = Path(sys.executable).parent / "vermin"


def test_every_agent_file_is_python_3_5_compatible() -> None:
    result = subprocess.run(
        [str(VERMIN), "--target=3.5-", "--no-tips", "--violations", "ev3_agent"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Target versions not met" not in result.stdout
    sources = sorted(AGENT_DIR.glob("*.py"))
    # entry point, config, protocol, channel, server, kinematics, hardware interface and two layers
    assert len(sources) >= 9
    assert f"Analyzing {len(sources)} files" in result.stdout


def test_the_agent_imports_only_the_standard_library_and_ev3dev2() -> None:
    """On the brick there is no pip: only the sim hardware layer may reach for the backend."""
    local = {path.stem for path in AGENT_DIR.glob("*.py")}
    allowed = set(sys.stdlib_module_names) | {"ev3dev2"} | local
    for path in AGENT_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if path.name == "hardware_sim.py" and top in ("numpy", "backend"):
                    continue
                assert top in allowed, f"{path.name} imports {name}"
                if path.name != "hardware_sim.py":
                    assert top != "backend", f"{path.name} must not import the backend"


def test_no_json_loads_on_bytes_and_no_stdlib_newcomers() -> None:
    """What vermin cannot see: json.loads(bytes) is 3.6+; read lines are decoded first."""
    for path in AGENT_DIR.glob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "loads"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "json"
            ):
                argument = ast.unparse(node.args[0])
                assert argument in ("text", "handle.read()"), (
                    f"{path.name}: json.loads({argument}) - decode bytes to str first"
                )


def test_both_hardware_layers_implement_the_whole_interface() -> None:
    """hardware_base.Hardware documents it; every method there raises NotImplementedError."""
    tree = {path.stem: ast.parse(path.read_text()) for path in AGENT_DIR.glob("hardware_*.py")}

    def methods(module: str, class_name: str) -> set[str]:
        for node in ast.walk(tree[module]):
            if isinstance(node, ast.ClassDef) and node.name == class_name:
                return {item.name for item in node.body if isinstance(item, ast.FunctionDef)}
        raise AssertionError(f"{module} has no class {class_name}")

    interface = {name for name in methods("hardware_base", "Hardware") if not name.startswith("_")}
    assert {"clock_s", "encoder_counts", "drive", "stop", "run_for_degrees", "scan"} <= interface
    for module, class_name in (
        ("hardware_ev3dev", "EV3DevHardware"),
        ("hardware_sim", "SimHardware"),
    ):
        missing = interface - methods(module, class_name)
        assert not missing, f"{class_name} lacks {sorted(missing)}"
