"""docker/ stays in step with the README, the bootstrap and the packages: the image runs the README's main command,
compose runs one service per node entry point with valid parameters, on loopback-only DDS, on an
internal network. Contract with the README: the two commands in the fenced block right after a line
``<!-- commands -->``."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"
MARKER = "<!-- commands -->"
CONTRACT_COMMANDS = ["scripts/mission.sh", "scripts/test.sh"]  # what the README's block will hold
NODE_ENTRIES = {
    "planner": ("haps_planner", "planner"),
    "platform_sim": ("haps_sim", "platform_sim"),
    "ground_station": ("ground_station", "ground_station"),
    "recorder": ("haps_bringup", "recorder"),
}


def commands_after_marker(text: str) -> list[str] | None:
    """Commands (shell comments dropped) of the first fenced block after the marker; None without it."""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == MARKER)
    except StopIteration:
        return None
    fence = next(i for i in range(start + 1, len(lines)) if lines[i].strip().startswith("```"))
    assert all(not lines[i].strip() for i in range(start + 1, fence)), "the block must follow the marker"
    end = next(i for i in range(fence + 1, len(lines)) if lines[i].strip().startswith("```"))
    commands = [" ".join(shlex.split(line, comments=True)) for line in lines[fence + 1 : end]]
    return [c for c in commands if c]


def readme_commands() -> list[str]:
    found = commands_after_marker(README.read_text()) if README.exists() else None
    return found if found is not None else CONTRACT_COMMANDS


def console_scripts(package: str) -> set[str]:
    text = (ROOT / "ros_ws" / "src" / package / "setup.py").read_text()
    return set(re.findall(r"['\"]\s*([\w.-]+)\s*=\s*[\w.]+:\w+\s*['\"]", text))


def compose_services() -> dict[str, dict]:
    return yaml.safe_load(COMPOSE.read_text())["services"]  # SafeLoader resolves the << merge keys


def entry_of(command: list[str]) -> tuple[str, str, list[str]] | None:
    """(package, executable, ROS arguments) of the node a service command runs."""
    words = shlex.split(command[-1]) if command[:2] == ["bash", "-c"] else list(command)
    for i, word in enumerate(words):
        match = re.search(r"install/lib/([\w]+)/([\w.-]+)$", word)
        if match:
            return match.group(1), match.group(2), words[i + 1 :]
        if word == "ros2" and words[i + 1 : i + 2] == ["run"]:
            return words[i + 2], words[i + 3], words[i + 4 :]
    return None


def overrides(ros_args: list[str]) -> dict[str, str]:
    """{parameter: value} of the -p overrides (a ``node:`` prefix dropped)."""
    pairs = [ros_args[i + 1].split(":=", 1) for i, word in enumerate(ros_args) if word == "-p"]
    return {key.rpartition(":")[2]: value for key, value in pairs}


def effective_parameters(node_name: str, ros_args: list[str]) -> dict[str, object]:
    """What rclpy hands a node named ``node_name`` started with ``ros_args`` (the params file resolved from the
    image's working directory, the checkout root): its parameter overrides, as the real node would see them."""
    import rclpy
    from conftest import domain_id
    from rclpy.context import Context
    from rclpy.node import Node

    args = [str(ROOT / a) if i and ros_args[i - 1] == "--params-file" else a for i, a in enumerate(ros_args)]
    context = Context()
    rclpy.init(context=context, domain_id=domain_id(), args=["compose", "--ros-args", *args])
    try:
        node = Node(node_name, context=context, automatically_declare_parameters_from_overrides=True)
        try:
            return {name: p.value for name, p in node.get_parameters_by_prefix("").items()}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_marker_parser_reads_the_block_right_after_the_marker():
    text = f"# t\n\n{MARKER}\n```bash\nscripts/mission.sh   # run\nscripts/test.sh\n```\n\n```\nother\n```\n"
    assert commands_after_marker(text) == CONTRACT_COMMANDS
    assert commands_after_marker("no marker here") is None


def test_readme_block_holds_the_main_and_the_test_command():
    if not README.exists() or commands_after_marker(README.read_text()) is None:
        pytest.skip("README.md has no '<!-- commands -->' block yet (the lead writes it)")
    assert readme_commands() == CONTRACT_COMMANDS


def test_dockerfile_runs_the_main_command_and_names_the_test_command():
    main, test = readme_commands()
    text = DOCKERFILE.read_text()
    cmd = [line for line in text.splitlines() if line.startswith("CMD ")]
    assert len(cmd) == 1
    assert " ".join(yaml.safe_load(cmd[0].removeprefix("CMD "))) == main
    comments = [line for line in text.splitlines() if line.lstrip().startswith("#")]
    assert any(test in line for line in comments)
    for script in (main, test):
        assert (ROOT / script).is_file()


def test_image_entry_point_runs_commands_in_the_bootstrapped_environment():
    """The ENTRYPOINT is scripts/in-env.sh; run here, it finds the haps-* commands as the image would."""
    import subprocess

    text = DOCKERFILE.read_text()
    entry = [line for line in text.splitlines() if line.startswith("ENTRYPOINT ")]
    assert len(entry) == 1 and yaml.safe_load(entry[0].removeprefix("ENTRYPOINT ")) == ["scripts/in-env.sh"]
    done = subprocess.run(
        ["bash", str(ROOT / "scripts" / "in-env.sh"), "haps-plan", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0 and "usage" in done.stdout.lower(), done.stderr[-2000:]


REQUIREMENTS = ["requirements.txt", "requirements-dev.txt"]  # the order the stamp hashes them in


def _bootstrap_stamp() -> str:
    """The requirements stamp scripts/bootstrap.sh computes for this checkout (its own two lines, run)."""
    import subprocess

    lines = (ROOT / "scripts" / "bootstrap.sh").read_text().splitlines()
    hash_fn = next(line for line in lines if line.startswith("_haps_hash()"))
    stamp = next(line for line in lines if line.startswith("_haps_req_stamp="))
    script = f'_haps_root={shlex.quote(str(ROOT))}\n{hash_fn}\n{stamp}\necho "$_haps_req_stamp"'
    return subprocess.run(["bash", "-c", script], capture_output=True, text=True, check=True).stdout.strip()


def test_dependency_layer_installs_both_requirements_files_with_the_bootstrap_stamp(tmp_path):
    """The image's dependency layer copies and installs requirements.txt and requirements-dev.txt (the image runs
    the tests) and writes the stamp the bootstrap computes, so the bootstrap in the next layer installs nothing."""
    import subprocess

    text = DOCKERFILE.read_text()
    copy = next(line for line in text.splitlines() if line.startswith("COPY ") and "bootstrap-cache" in line)
    assert all(name in copy.split() for name in REQUIREMENTS), copy
    run = text[text.index("RUN python3.11 -m venv .venv") :].split("\n\n")[0].replace("\\\n", " ")
    assert all(f"-r bootstrap-cache/{name}" in run for name in REQUIREMENTS), run
    assert (ROOT / "requirements-dev.txt").read_text().count("-r requirements.txt") == 1
    step = next(s for s in run.split("&&") if ".requirements.stamp" in s)
    cache = tmp_path / "bootstrap-cache"
    cache.mkdir()
    for name in REQUIREMENTS:
        (cache / name).write_bytes((ROOT / name).read_bytes())
    (tmp_path / ".venv").mkdir()
    subprocess.run(["bash", "-c", step], cwd=tmp_path, check=True)
    assert (tmp_path / ".venv" / ".requirements.stamp").read_text().strip() == _bootstrap_stamp()


def test_compose_has_one_service_per_node_entry_point():
    services = compose_services()
    entries = {name: entry_of(list(s.get("command", []))) for name, s in services.items()}
    nodes = {name: e for name, e in entries.items() if e is not None}
    assert set(nodes) == set(NODE_ENTRIES)
    for name, (package, executable, _args) in nodes.items():
        assert (package, executable) == NODE_ENTRIES[name]
        assert executable in console_scripts(package), (name, package, executable)


def test_compose_parameters_exist_and_the_simulator_is_flow_controlled():
    """Every -p names a parameter the node declares (a misspelt one is silently ignored by rclpy); no pacing
    flags (the flow control replaced min_echo_subscribers, max_echo_rate_hz and real_time_factor)."""
    from haps_model.params import load_document, ros_parameters

    document = load_document()
    recorder_names = {
        "output_path",
        "topics",
        "exclude_topics",
        "discovery_period_s",
        "chunk_size_bytes",
        "max_chunk_interval_s",
    }
    for name, service in compose_services().items():
        entry = entry_of(list(service.get("command", [])))
        if entry is None:
            continue
        args = overrides(entry[2])
        assert "--params-file" in entry[2], name
        for key in args:
            if name == "recorder":
                assert key in recorder_names, key
            else:
                section, _, leaf = key.partition(".")
                assert section == name and leaf in ros_parameters(document, name).get(name, {}), (name, key)
        if name == "platform_sim":
            assert not set(args) & {
                "platform_sim.min_echo_subscribers",
                "platform_sim.max_echo_rate_hz",
                "platform_sim.real_time_factor",
            }, args
        if name == "ground_station":
            assert args.get("ground_station.output_dir")


@pytest.mark.ros
@pytest.mark.parametrize("service", sorted(NODE_ENTRIES))
def test_compose_overrides_take_effect(service):
    """Each -p reaches its node with that value: rclpy drops a plain -p that the params file's
    ``/**/<node>`` section also sets, silently (it did so for ground_station.output_dir)."""
    _package, executable, ros_args = entry_of(list(compose_services()[service]["command"]))
    effective = effective_parameters(executable, ros_args)
    for key, value in overrides(ros_args).items():
        assert str(effective.get(key)) == value, (service, key, effective.get(key))


def test_compose_runs_every_flow_consumer_of_the_simulator():
    """The sim holds sim time until each of its flow consumers says hello: every one must be a compose
    service running that node (a consumer that never comes would hold the mission for ever), and the ground
    station and the recorder must be among them (they must see every message), and the planner (it holds the
    platform while it re-plans from the flown state)."""
    _package, executable, ros_args = entry_of(list(compose_services()["platform_sim"]["command"]))
    consumers = set(effective_parameters(executable, ros_args)["platform_sim.flow_consumers"])
    assert consumers == {"ground_station", "recorder", "planner"}
    running = {entry_of(list(s["command"]))[1] for s in compose_services().values() if entry_of(list(s["command"]))}
    assert consumers <= running


def test_recorder_declares_the_names_compose_uses(ros_context, tmp_path):
    from haps_bringup.recorder_node import Recorder

    node = Recorder(output_path=str(tmp_path / "r.mcap"), context=ros_context)
    try:
        declared = set(node.list_parameters([], 0).names)
    finally:
        node.destroy_node()
    args = overrides(entry_of(list(compose_services()["recorder"]["command"]))[2])
    assert set(args) <= declared


def test_every_service_keeps_dds_on_loopback_in_an_internal_network():
    document = yaml.safe_load(COMPOSE.read_text())
    for name, service in document["services"].items():
        environment = service.get("environment", {})
        if isinstance(environment, list):
            environment = dict(item.split("=", 1) for item in environment)
        assert environment.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST", name
        networks = service.get("networks", [])
        assert service.get("network_mode", "").startswith("service:") or networks, name
        for network in networks:
            assert document["networks"][network].get("internal") is True, (name, network)
