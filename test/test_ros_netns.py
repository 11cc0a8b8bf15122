"""A DG on "another machine": the nodes of dg2 (droop, lrmpc) in network namespace A, the
plant, dg1's nodes and the orchestrator in namespace B, joined only by a veth pair
(10.231.0.1/30 - 10.231.0.2/30; ``--discovery subnet --interface <its veth address>``:
the subnet DDS profile, UDP on that interface only, inside the two namespaces only). The
launcher of A learns the run id from B's announcement; the run completes and its summary
equals an in-process run's.

Needs root and iproute2 (``ip netns``); skipped otherwise. Every process of the ROS run is
inside one of the two namespaces, which are deleted at the end whatever happens.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: netns test skipped")

from conftest import ros_env, script_command  # noqa: E402

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.apps.results.summary import summarize  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ADDR_A, ADDR_B = "10.231.0.1/30", "10.231.0.2/30"
LAUNCH = script_command("lrmpc-launch", "lrmpc_ros.apps.orchestrator.cli")


def _skip_reason() -> str | None:
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "needs root (ip netns)"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@pytest.fixture
def namespaces():
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    tag = os.getpid() % 100000
    a, b = f"lrmpc-a-{tag}", f"lrmpc-b-{tag}"
    va, vb = f"lrva{tag}", f"lrvb{tag}"
    made = []
    try:
        try:
            for ns in (a, b):
                _ip("netns", "add", ns)
                made.append(ns)
        except subprocess.CalledProcessError as exc:
            pytest.skip(f"cannot create network namespaces: {exc.stderr.strip()}")
        # the veth pair is created directly inside the two namespaces
        _ip("link", "add", va, "netns", a, "type", "veth", "peer", "name", vb, "netns", b)
        for ns, dev, addr in ((a, va, ADDR_A), (b, vb, ADDR_B)):
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", addr, "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast
        yield a, b, vb
    finally:
        for ns in made:  # deleting a namespace kills its end of the veth, and so the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _in_ns(ns: str, *cmd: str) -> list[str]:
    return ["ip", "netns", "exec", ns, *cmd]


def test_dg2_in_another_namespace_gives_the_same_run(data_dir, namespaces, ros_domain, tmp_path):
    ns_a, ns_b, veth_b = namespaces
    path = data_dir / "ros-two-dg-droop.yaml"
    common = [
        "--scenario",
        str(path),
        "--controller",
        "mpc",
        "--seed",
        "1",
        "--domain-id",
        str(ros_domain),
        "--discovery",
        "subnet",
    ]
    # the subnet profile has no shared memory, which would bypass the veth
    env = ros_env(ros_domain)
    dg2 = subprocess.Popen(
        _in_ns(
            ns_a,
            *LAUNCH,
            *common,
            "--interface",
            ADDR_A.split("/")[0],
            "--only-dg",
            "dg2",
            "--out",
            str(tmp_path / "a"),
        ),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        main = subprocess.run(
            _in_ns(
                ns_b,
                *LAUNCH,
                *common,
                "--interface",
                ADDR_B.split("/")[0],
                "--external-dgs",
                "dg2",
                "--out",
                str(tmp_path / "b"),
                "--no-figures",
                "--quiet",
                "--startup-timeout",
                "60",
            ),
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        out_a, _ = dg2.communicate(timeout=60)
    finally:
        if dg2.poll() is None:
            dg2.kill()
            dg2.wait(timeout=10)
    assert main.returncode == 0, main.stdout + main.stderr
    stats = json.loads(
        subprocess.run(
            ["ip", "-n", ns_b, "-s", "-j", "link", "show", veth_b],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    rx, tx = stats[0]["stats64"]["rx"]["bytes"], stats[0]["stats64"]["tx"]["bytes"]
    assert rx > 100_000 and tx > 100_000, (rx, tx)  # the lockstep traffic crossed the veth
    assert dg2.returncode == 0, out_a
    logs_b = sorted(p.name for p in (tmp_path / "b" / "logs").iterdir())
    logs_a = sorted(p.name for p in (tmp_path / "a" / "logs").iterdir())
    assert not any(n.startswith("dg2") for n in logs_b), logs_b  # dg2 ran only in A
    assert any(n.startswith("dg2_droop") for n in logs_a) and any(
        n.startswith("dg2_lrmpc") for n in logs_a
    ), logs_a

    s_ros = json.loads((tmp_path / "b" / "summary.json").read_text())
    sc = load_scenario(path)
    ref, _ = run_inprocess(sc, "mpc", 1, default_settings(sc.dg_names, "mpc"), progress=False)
    s_ref = json.loads(json.dumps(summarize(ref)))
    assert s_ros["status"] == "ok" and s_ros["steps"] == sc.n_steps
    for dg in sc.dg_names:
        assert s_ros["dgs"][dg]["thd_percent"] == s_ref["dgs"][dg]["thd_percent"], dg
        assert s_ros["dgs"][dg]["missed_steps"] == 0, dg
    assert s_ros["sharing"] == s_ref["sharing"]
    assert s_ros["network"] == s_ref["network"]
