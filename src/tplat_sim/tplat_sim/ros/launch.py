"""``tplat run``: start the nodes a scene needs as separate processes, and stop them.

There is no ``ros2 launch`` in the PyPI wheels, so this is tplat's own launcher.
It starts the recorder (with ``--record``), the camera node (only with
``camera_node``; by default the hardware node publishes the camera frames of its
own stub) and the self-sensing node ``sensing`` (actuator level and EKF in one
process; ``split_sensing`` runs them as the ``lengths`` and ``pose`` nodes
instead) first, then the hardware node. Its sample clock starts only when the
expected subscribers (including the recorder's, on the other nodes' outputs)
are matched. When the hardware node finishes the scene, the
others get SIGINT after a grace period. On Ctrl-C, SIGINT/SIGTERM go to every
node. The exit status is non-zero if a node died or failed.

Each node loads its package's ``config/<node>.yaml`` (``--params-file``; the run's own settings
follow as ``-p`` overrides, and ``params_file`` adds the user's file after those). The hardware,
sensing and controller nodes are managed (lifecycle) nodes, started with ``autostart:=false``:
this launcher configures them all, and only if every configure succeeded activates them,
consumers first and the hardware last (:func:`bring_up`). A failed configure (a bad calibration
file, say) stops the run before anything was activated.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tplat_sensing.calibration import reference_path
from tplat_sensing.network import ros_network_env
from tplat_sim.scene import Scene

#: the managed (lifecycle) nodes among those tplat run starts
MANAGED = ("hardware", "sensing", "controller")
#: node -> (package, config file) of the parameters it loads (src/<package>/config)
CONFIG_FILES = {"hardware": ("tplat_sim", "hardware.yaml"), "camera": ("tplat_sim", "camera.yaml"),
                "sensing": ("tplat_sensing", "sensing.yaml"), "lengths": ("tplat_sensing", "lengths.yaml"),
                "pose": ("tplat_sensing", "pose.yaml"), "controller": ("tplat_sensing", "controller.yaml")}  # fmt: skip


def config_file(node: str) -> Path:
    """The YAML parameters of a node: its package's ``config/`` next to the sources (a checkout or an
    editable install), else the package's share directory (a colcon install)."""
    package, name = CONFIG_FILES[node]
    module = __import__(package)
    here = Path(module.__file__).resolve().parents[1] / "config" / name
    if here.is_file():
        return here
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package)) / "config" / name


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    expected_to_exit: bool = False
    started: float = 0.0
    ended: float | None = None
    cpu_s: float | None = None
    managed: bool = False

    def poll(self) -> int | None:
        """Reap the process if it ended, keeping its CPU time (rusage); returns its exit status or None."""
        if self.popen.returncode is not None:
            return self.popen.returncode
        pid, status, usage = os.wait4(self.popen.pid, os.WNOHANG)
        if pid == 0:
            return None
        self.popen.returncode = os.waitstatus_to_exitcode(status)
        self.ended = time.monotonic()
        self.cpu_s = usage.ru_utime + usage.ru_stime
        return self.popen.returncode

    def wait(self, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.popen.args, timeout)
            time.sleep(0.02)
        return self.popen.returncode  # type: ignore[return-value]


def _ros_args(ns: str, params: dict[str, object]) -> list[str]:
    args = ["--ros-args", "-r", f"__ns:=/{ns.strip('/')}" if ns.strip("/") else "__ns:=/"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return args


def bring_up(procs: list[Proc], ns: str, env: dict[str, str], *, timeout: float = 120.0, quiet: bool = False,
             report: dict | None = None, recorded: bool = False) -> str | None:  # fmt: skip
    """Configure every managed node, then activate them (the hardware last); returns why it failed, or None.

    ``recorded``: a recorder runs, so the first transition waits until it has subscribed to every
    managed node's ``transition_event`` (volatile: it would miss the transitions before it joined).

    Nothing is activated unless every configure succeeded, so a bad calibration leaves no
    half-started chain. The transitions go through :class:`~tplat_sensing.ros.lifecycle_client.LifecycleClient`
    from a short-lived node of this process, in the nodes' DDS domain.
    """
    managed = [p for p in procs if p.managed]
    if not managed:
        return None
    from tplat_sensing.ros.lifecycle_client import lifecycle_session

    prefix = "/" + ns.strip("/") if ns.strip("/") else ""
    fqn = {p.name: f"{prefix}/{p.name}" for p in managed}
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in saved if k in env})
    log: list[dict[str, object]] = []
    if report is not None:
        report["lifecycle"] = log
    try:
        with lifecycle_session("tplat_run", alive=lambda: all(p.poll() is None for p in procs)) as client:
            missing = client.wait_for(list(fqn.values()), timeout)
            if missing:
                dead = [p.name for p in procs if p.poll() is not None]
                return (f"node(s) {', '.join(dead)} ended before the chain was up" if dead else
                        f"no lifecycle services from {', '.join(missing)} within {timeout:g} s")  # fmt: skip
            if recorded:  # the recorder discovers topics every 0.2 s: under load (CI) it once joined after them all
                unheard = client.wait_subscribed([f"{f}/transition_event" for f in fqn.values()], timeout)
                dead = [p.name for p in procs if p.poll() is not None]
                if dead:
                    return f"node(s) {', '.join(dead)} ended before the chain was up"
                if unheard and not quiet:
                    print(f"tplat run: the recorder did not subscribe to {', '.join(unheard)} within {timeout:g} s; "
                          "their lifecycle transitions are not recorded", file=sys.stderr)  # fmt: skip

            def transition(names: list[str], label: str) -> str | None:
                t0 = time.monotonic()
                ok = client.change([fqn[n] for n in names], label, timeout)
                log.extend({"node": n, "transition": label, "ok": ok[fqn[n]], "s": round(time.monotonic() - t0, 3)}
                           for n in names)  # fmt: skip
                failed = [n for n in names if not ok[fqn[n]]]
                dead = [p.name for p in procs if p.poll() is not None]
                if dead:
                    return f"node(s) {', '.join(dead)} ended during {label}"
                if not quiet:
                    print(f"tplat run: {label} {', '.join(names)}: " + ("ok" if not failed else f"FAILED ({', '.join(failed)})")
                          + f" in {time.monotonic() - t0:.1f} s", file=sys.stderr)  # fmt: skip
                if failed:
                    return f"node(s) {', '.join(failed)} failed to {label} (see the node's error above)"
                return None

            names = [p.name for p in managed]
            consumers = [n for n in names if n != "hardware"]
            return (transition(names, "configure") or (transition(consumers, "activate") if consumers else None)
                    or (transition(["hardware"], "activate") if "hardware" in names else None))  # fmt: skip
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_scene(scene_ref: str, scene: Scene, *, ns: str = "tplat", record: str | None = None, seed: int = 0,
              plant_seed: int = 1, duration: float | None = None, block_size: int = 20,
              command_source: str = "scene", force: bool = False, quiet: bool = False, sensing: bool = True,
              calib: str | None = None, split_sensing: bool = False, camera_node: bool = False,
              sensing_params: dict[str, object] | None = None, report: dict | None = None,
              extra_estimators: tuple[str, ...] = (), subscriber_timeout: float = 120.0,
              domain_id: int | None = None, fidelity: str = "", raw_draw: bool = False,
              controller: str = "", controller_params: dict[str, object] | None = None,
              params_file: str | None = None, record_topics: tuple[str, ...] = ()) -> int:  # fmt: skip
    """Run the scene live; returns the exit status (0 = all nodes finished cleanly).

    ``sensing_params`` go to the sensing node; ``extra_estimators`` (e.g. ``("ekf3",)``)
    run as pose nodes on the same ``dea/estimates``, publishing under ``pose_<name>/``.
    ``subscriber_timeout``: how long the hardware node waits for the other nodes to subscribe
    (they load their kernels first) before it fails the run. ``domain_id``: the DDS domain (else the
    environment's); discovery stays on this host unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
    ``fidelity`` ('' = the scene's, 'ideal', 'realistic') and ``raw_draw`` go to the hardware and
    camera nodes, which draw the same plant. ``controller`` (sensorless | camera | openloop) closes the
    loop: the controller node (``controller_params``: its ``program`` and gains) commands the
    amplifiers on ``voltage_command``, and the sensing node publishes ``pose/health`` for it.
    ``params_file``: a parameter YAML of the user's, loaded by every node after the packaged one and
    the run's settings (keys ``/**/<node>``). ``report`` (a dict) receives each
    node's CPU seconds and lifetime: ``report["cpu"][name] = {"cpu_s", "wall_s"}``, and
    ``report["lifecycle"]``: the transitions sent and their results. ``record_topics``: record only these
    (names relative to the namespace; default every topic under it): the clock then waits only for the
    recorder's subscriptions to them, and the lifecycle transitions are recorded only if listed (and then
    not waited for: the first ones may be missed).
    """
    py = sys.executable
    if not calib:  # the reference calibration of the rig this run simulates (ideal or realistic)
        calib = str(reference_path((scene.with_fidelity(fidelity) if fidelity else scene).fidelity.level))
    scene_arg = scene_ref if not Path(scene_ref).is_file() else str(Path(scene_ref).resolve())
    common: dict[str, object] = {"scene": scene_arg, "seed": seed, "plant_seed": plant_seed}
    if fidelity:  # rcl cannot parse an empty override ('-p fidelity:=')
        common["fidelity"] = fidelity
    if raw_draw:
        common["raw_draw"] = True
    procs: list[Proc] = []
    out = None if not quiet else subprocess.DEVNULL
    env = {**ros_network_env(domain_id), "PYTHONUNBUFFERED": "1"}

    def start(name: str, module: str, extra: list[str], params: dict[str, object],
              remaps: dict[str, str] | None = None) -> None:  # fmt: skip
        kind = name if name in CONFIG_FILES else ("pose" if name.startswith("pose_") else None)
        managed = name in MANAGED
        if managed:
            params = {**params, "autostart": False}
        cmd = [py, "-m", module, *extra, "--ros-args", *(["--params-file", str(config_file(kind))] if kind else [])]
        cmd += _ros_args(ns, params)[1:]
        if params_file and kind:
            cmd += ["--params-file", str(Path(params_file).resolve())]
        for a, b in (remaps or {}).items():
            cmd += ["-r", f"{a}:={b}"]
        procs.append(Proc(name, subprocess.Popen(cmd, stdout=out, stderr=None, env=env), started=time.monotonic(),
                          managed=managed))  # fmt: skip

    def recorded(topic: str) -> bool:
        return bool(record) and (not record_topics or topic in record_topics)

    if record:
        start("recorder", "tplat_sim.ros.recorder", [record, *(["--force"] if force else []),
                                                      *(["--topics", *record_topics] if record_topics else [])], {})  # fmt: skip
    if scene.needs_camera and camera_node:
        start("camera", "tplat_sim.ros.camera_node", [], common)
    if controller:
        if not (scene.needs_electrical and sensing) or split_sensing:
            raise ValueError("a controller needs the sensing node (an amplifier scene, not --no-sensing or split)")
        command_source = "topic"
    if scene.needs_electrical and sensing:
        extra = {"calib": calib} if calib else {}
        extra.update(sensing_params or {})
        if controller:
            extra["publish_health"] = True
        if split_sensing:
            start("lengths", "tplat_sensing.ros.lengths_node", [], extra)
            start("pose", "tplat_sensing.ros.pose_node", [], extra)
        else:
            start("sensing", "tplat_sensing.ros.sensing_node", [], extra)
        for est in extra_estimators:  # a second filter on the same length estimates, under pose_<est>/
            node = f"pose_{est}"
            start(node, "tplat_sensing.ros.pose_node", [],
                  {**({"calib": calib} if calib else {}), "estimator": est, "integrator": "sdirk" if est == "ekf3" else "rk4"},
                  {"__node": node, "pose/odometry": f"{node}/odometry", "pose/diagnostics": f"{node}/diagnostics",
                   "pose/reset": f"{node}/reset"})  # fmt: skip
    if controller:
        start("controller", "tplat_sensing.ros.controller_node", [],
              {**({"calib": calib} if calib else {}), "controller": controller, **(controller_params or {})})  # fmt: skip
    hw_params = {**common, "block_size": block_size, "command_source": command_source, "start_delay": 0.5,
                 "wait_for_subscribers": int(recorded("amplifier/samples")) + int(scene.needs_electrical and sensing),
                 "wait_for_truth_subscribers": int(recorded("ground_truth/state")) + int(scene.needs_camera and camera_node),
                 "camera": not camera_node, "subscriber_timeout": subscriber_timeout}  # fmt: skip
    waits: list[tuple[str, int]] = []
    if record:  # the recorder must be subscribed to the other nodes' outputs too before the clock starts
        # dea/estimates has the pose nodes as subscribers besides the recorder: counting only one let the clock
        # start before the recorder had subscribed, and it missed the first second (seen under load)
        estimate_readers = 1 + int(split_sensing) + len(extra_estimators)
        waits = ([("camera/pose", 1), ("camera/dea_lengths", 1)] if scene.needs_camera else []) + (
            [("dea/estimates", estimate_readers), ("pose/odometry", 1), *((f"pose_{e}/odometry", 1) for e in extra_estimators)]
            if scene.needs_electrical and sensing else [])  # fmt: skip
        if controller:
            waits += [("pose/health", 2), ("voltage_command", 2), ("controller/state", 1)]
        # each entry counts the recorder once: not where it does not record the topic (record_topics)
        waits = [(t, n - int(not recorded(t))) for t, n in waits]
        waits = [(t, n) for t, n in waits if n > 0]
    if controller:  # the controller subscribes to the pose last, once its well map is built
        waits = [(t, n + int(t == "pose/odometry" or (t == "camera/pose" and controller == "camera")))
                 for t, n in waits]  # fmt: skip
        if not any(t == "pose/odometry" for t, _ in waits):
            waits.append(("pose/odometry", 1))
    if waits:
        hw_params["wait_for_topics"] = "[" + ",".join(f"'{t}:{n}'" for t, n in waits) + "]"
    if duration:
        hw_params["duration"] = float(duration)
    start("hardware", "tplat_sim.ros.hardware_node", [], hw_params)
    hardware = procs[-1]
    status = 0
    interrupted = False

    def stop_all(sig: int = signal.SIGINT) -> None:
        for p in procs:
            if p.poll() is None:
                p.expected_to_exit = True
                p.popen.send_signal(sig)

    def on_term(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        failure = bring_up(
            procs,
            ns,
            env,
            timeout=subscriber_timeout,
            quiet=quiet,
            report=report,
            recorded=bool(record) and not record_topics,
        )
        if failure:
            print(f"tplat run: {failure}; stopping the nodes", file=sys.stderr)
            status = 1
            stop_all()
        while not failure:
            time.sleep(0.1)
            dead = [p for p in procs if p.poll() is not None and not p.expected_to_exit]
            if hardware.poll() is not None and hardware.popen.returncode == 0:
                hardware.expected_to_exit = True
                time.sleep(1.0)  # camera latency and the recorder's last messages
                stop_all()
                break
            failed = [p for p in dead if p is not hardware or p.popen.returncode != 0]
            if failed:
                for p in failed:
                    print(f"tplat run: node '{p.name}' exited with status {p.popen.returncode}", file=sys.stderr)
                status = 1
                stop_all()
                break
    except KeyboardInterrupt:
        interrupted = True
        stop_all()
    finally:
        deadline = time.monotonic() + 10.0
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"tplat run: node '{p.name}' did not stop; killing it", file=sys.stderr)
                p.popen.kill()
                p.wait(timeout=10)
                status = 1
        signal.signal(signal.SIGTERM, old)
    for p in procs:
        rc = p.popen.returncode
        if rc not in (0, -signal.SIGINT, 130) and not (interrupted and rc in (-signal.SIGTERM,)):
            print(f"tplat run: node '{p.name}' ended with status {rc}", file=sys.stderr)
            status = status or 1
    if report is not None:
        report["cpu"] = {p.name: {"cpu_s": p.cpu_s, "wall_s": p.ended - p.started} for p in procs
                         if p.cpu_s is not None and p.ended is not None}  # fmt: skip
    if not quiet:
        print("tplat run: CPU per node (user + system over the node's lifetime, including start-up):")
        for p in procs:
            if p.cpu_s is not None and p.ended is not None:
                wall = p.ended - p.started
                print(
                    f"  {p.name:9s} {p.cpu_s:7.2f} s CPU in {wall:6.1f} s = {100 * p.cpu_s / wall:5.1f} % of one core"
                )
    if interrupted and status == 0:
        return 130
    return status
