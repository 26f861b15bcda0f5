"""`usv-swarm` command line: the composition root that wires the packages into a run."""

from __future__ import annotations

import argparse
import functools
import signal
import sys
from pathlib import Path
from typing import Any

from bridge.config import ConfigError, from_dict, load_yaml_mapping
from bridge.endpoint import EndpointError, parse_endpoint
from usv_swarm import __version__
from usv_swarm.scenario_library import resolve


def _sitl(args: argparse.Namespace) -> int:
    from autopilot_sim.param_store import DEFAULT_STATE_DIR, ParamStore
    from autopilot_sim.scenario import FleetConfig
    from autopilot_sim.sitl_host import SitlHost
    from bridge.clock import WallClock
    from bridge.heap import frozen_heap

    seed = args.seed
    fleet_data: dict = {}
    data: dict = {}
    try:
        scenario = resolve(args.scenario) if args.scenario else None
        if scenario is not None:
            data = load_yaml_mapping(scenario)
            fleet_data = dict(from_dict(dict[str, Any], data.get("fleet") or {}, str(scenario), "fleet"))
            if seed is None:
                seed = from_dict(int, data.get("seed", 1), str(scenario), "seed")
        data = _with_dataplane_flags(data, args)
        if args.count is not None:
            fleet_data["count"] = args.count  # a scenario's explicit `boats:` list still wins
        cfg = from_dict(FleetConfig, fleet_data, source=str(scenario or "<command line>"), path="fleet")
        if args.out:
            parse_endpoint(args.out)
        clock = WallClock(args.speedup)
        cfg = _with_wall_epoch(cfg, clock)
        seed = seed if seed is not None else 1
        state_dir = args.state_dir or DEFAULT_STATE_DIR
        store = ParamStore(state_dir, lambda text: print(f"usv-swarm sitl: warning: {text}",
                                                         file=sys.stderr, flush=True))
        if args.wipe:
            wiped = store.wipe(len(cfg.resolved_boats()))
            print(f"usv-swarm sitl: wiped {wiped} saved parameter file(s) in {state_dir}", flush=True)
        host = SitlHost(cfg, seed, clock, base_port=args.base_port, out=args.out,
                        param_store=store)
        factory = _sitl_dataplane(host, data, seed, str(scenario or "<command line>"))
    except (ConfigError, EndpointError, ValueError, OSError) as exc:
        print(f"usv-swarm sitl: {exc}", file=sys.stderr)
        return 2
    stop_requested = _stop_on_signals()
    for sysid, url in host.endpoints:
        print(f"boat sysid={sysid} mavlink={url}", flush=True)
    if args.out:
        print(f"all boats also on {args.out}", flush=True)
    print(f"usv-swarm sitl: {len(host.boats)} boats, speedup {args.speedup:g}; Ctrl-C to stop",
          flush=True)
    if factory is not None:
        where = factory.cfg.zenoh.connect or (factory.router_endpoint,)
        print(f"data plane: zenoh {', '.join(where)} fleet={factory.cfg.fleet}; {_security_line(factory)}",
              flush=True)
    try:
        with frozen_heap():  # the fleet built above lives for the run
            host.run(stop_requested)
    finally:
        host.close()
        if factory is not None:
            factory.close()
    print(f"usv-swarm sitl: stopped at sim time {host.now_us / 1e6:.1f} s", flush=True)
    return 0


def _sitl_dataplane(host, data: dict, seed: int, source: str):
    """With a `dataplane:` section, publish each boat's state (and, with a `world:`, its
    detections and the truth) over Zenoh; returns the factory owning the sessions, or None."""
    from autopilot_sim.world import World, WorldConfig
    from autopilot_sim.world_publisher import WorldPublisher
    from bridge.dataplane import DataPlaneConfig, DataPlaneFactory
    from bridge.rng import RngStreams

    if "dataplane" not in data:
        return None
    dp = from_dict(DataPlaneConfig, data["dataplane"] or {}, source=source, path="dataplane")
    if dp.transport != "zenoh":
        raise ConfigError(source, "dataplane.transport",
                          "usv-swarm sitl publishes for other processes: must be 'zenoh'")
    world = None
    if data.get("world") is not None:
        wcfg = from_dict(WorldConfig, data["world"], source=source, path="world")
        world = World(wcfg, list(range(1, len(host.boats) + 1)), RngStreams(seed), source)
    factory = DataPlaneFactory(dp)
    publisher = WorldPublisher(host.fleet.n, host.fleet.snapshot, world, factory.open(), dp.state_rate_hz)
    host.tick_hooks.append(publisher.step)
    return factory


def _add_dataplane_flags(parser: argparse.ArgumentParser) -> None:
    """Flags over the scenario's `dataplane.zenoh` section; any of them selects Zenoh."""
    g = parser.add_argument_group("Zenoh data plane (override dataplane.zenoh; any of them selects zenoh)")
    g.add_argument("--zenoh-listen", default=None, metavar="ENDPOINT",
                   help="where the embedded router listens, e.g. tls/0.0.0.0:7447 (default tcp/127.0.0.1:0)")
    g.add_argument("--zenoh-connect", action="append", default=None, metavar="ENDPOINT",
                   help="join this router instead of embedding one (repeatable), e.g. tls/10.0.0.2:7447")
    g.add_argument("--tls-ca", default=None, metavar="PEM", help="CA certificate the peer's certificate must chain to")
    g.add_argument("--tls-cert", default=None, metavar="PEM",
                   help="this node's certificate (the router's; a client's with --mtls)")
    g.add_argument("--tls-key", default=None, metavar="PEM", help="the private key of --tls-cert")
    g.add_argument("--mtls", action="store_true", default=None, help="mutual TLS: clients present certificates too")
    g.add_argument("--zenoh-credentials", default=None, metavar="FILE",
                   help="user:password lines (Zenoh usrpwd): checked by the embedded router, presented by clients")
    g.add_argument("--zenoh-insecure", action="store_true", default=None,
                   help="no user/password and no access control (the embedded router's default has both)")


def _with_dataplane_flags(data: dict, args: argparse.Namespace) -> dict:
    """`data` (a scenario mapping) with the data-plane flags merged into `dataplane.zenoh`;
    the loader then checks the result as if it had been written in the file."""
    flags = {k: getattr(args, k) for k in ("zenoh_listen", "zenoh_connect", "tls_ca", "tls_cert", "tls_key", "mtls",
                                           "zenoh_credentials", "zenoh_insecure")}
    if all(v is None for v in flags.values()):
        return data
    dp = dict(from_dict(dict[str, Any], data.get("dataplane") or {}, "<command line>", "dataplane"))
    zenoh = dict(from_dict(dict[str, Any], dp.get("zenoh") or {}, "<command line>", "dataplane.zenoh"))
    security = dict(from_dict(dict[str, Any], zenoh.get("security") or {}, "<command line>",
                              "dataplane.zenoh.security"))
    if flags["zenoh_listen"]:
        zenoh["router_listen"] = flags["zenoh_listen"]
    if flags["zenoh_connect"]:
        zenoh["connect"] = flags["zenoh_connect"]
    tls = {k: v for k, v in (("root_ca_certificate", flags["tls_ca"]), ("certificate", flags["tls_cert"]),
                             ("private_key", flags["tls_key"]), ("mtls", flags["mtls"])) if v is not None}
    if tls:
        security["tls"] = {**(security.get("tls") or {}), **tls}
    if flags["zenoh_credentials"]:
        security.update(auth="file", credentials_file=flags["zenoh_credentials"])
    if flags["zenoh_insecure"]:
        security.update(auth="off", access_control=False)
        security.pop("credentials_file", None)
    return {**data, "dataplane": {**dp, "transport": "zenoh", "zenoh": {**zenoh, "security": security}}}


def _security_line(factory) -> str:
    """How the data plane is secured, for the start-up banner."""
    sec = factory.cfg.zenoh.security
    parts = []
    if sec.tls is not None:
        parts.append("mTLS" if sec.tls.mtls else "TLS")
    if factory.credentials_file is not None:
        parts.append(f"user/password from {factory.credentials_file}")
    elif sec.auth == "file":
        parts.append(f"user/password from {sec.credentials_file}")
    if sec.access_control and factory.credentials_file is not None:
        parts.append("access control")
    return ", ".join(parts) if parts else "UNSECURED (no TLS, no credentials, no access control)"


def _stop_on_signals():
    """SIGINT/SIGTERM set a flag instead of raising; returns the function that reads it, so
    loops stop cleanly and keep what they wrote."""
    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    return lambda: stop["flag"]


def _with_wall_epoch(cfg, clock):
    """Real-time runs stamp SYSTEM_TIME and signing with the wall clock's start."""
    import dataclasses

    return dataclasses.replace(cfg, epoch_unix_s=clock.unix_start_s)


def _load_mission(name_or_path: str, seed: int | None, args: argparse.Namespace | None = None):
    """The scenario `name_or_path` (a file, or a packaged scenario's name) as a MissionConfig
    (seed and, from `args`, data-plane flags overridden if given)."""
    import dataclasses

    from usv_swarm.mission_config import MissionConfig

    path = resolve(name_or_path)
    data = load_yaml_mapping(path)
    if args is not None:
        data = _with_dataplane_flags(data, args)
    cfg = from_dict(MissionConfig, data, source=str(path))
    return dataclasses.replace(cfg, seed=seed) if seed is not None else cfg


class _Progress:
    """A one-line progress bar on stderr: sim time, share done, real-time factor."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled

    def __call__(self, sim_s: float, duration_s: float, rtf: float) -> None:
        if not self.enabled:
            return
        done = min(1.0, sim_s / duration_s)
        bar = "#" * int(done * 30)
        sys.stderr.write(f"\r[{bar:<30}] {sim_s:7.1f}/{duration_s:.0f} s sim  {rtf:6.1f}x real time")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _run(args: argparse.Namespace) -> int:
    from usv_swarm.inprocess import run_mission
    from usv_swarm.results import EXIT_CODES

    if args.deploy == "processes":
        from usv_swarm.processes import run_processes

        run_mission = functools.partial(run_processes, planner_processes=args.planner_processes)  # noqa: F811
    elif args.planner_processes is not None:
        print("usv-swarm run: --planner-processes needs --deploy processes", file=sys.stderr)
        return 2
    try:
        cfg = _load_mission(args.scenario, args.seed, args)
    except (ConfigError, ValueError) as exc:
        print(f"usv-swarm run: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"{cfg.name}-seed{cfg.seed}"
    view = None
    if args.view is not None:
        from usv_swarm.live import LiveView

        try:
            view = LiveView(cfg, args.view)
        except OSError as exc:
            print(f"usv-swarm run: --view {args.view}: cannot serve on 127.0.0.1: {exc}", file=sys.stderr)
            return 2
        print(f"usv-swarm run: live view at {view.url}", flush=True)
    stop_requested = _stop_on_signals()
    progress = _Progress(not args.quiet and sys.stderr.isatty())
    try:
        summary = run_mission(cfg, out, should_stop=stop_requested, progress=progress, source=str(args.scenario),
                              speedup=args.speedup, observer=view)
    except (ConfigError, ValueError, OSError) as exc:
        progress.close()
        print(f"usv-swarm run: {exc}", file=sys.stderr)
        return 2
    finally:
        if view is not None:
            view.close()
    progress.close()
    m = summary["metrics"]
    state = {"complete": "finished", "interrupted": "interrupted at", "failed": "failed at"}[summary["status"]]
    print(f"usv-swarm run: {cfg.name} seed {cfg.seed} {state} {summary['sim_time_s']:.0f} s sim in "
          f"{summary['wall']['seconds']:.1f} s ({summary['wall']['realtime_factor']:.0f}x real time)")
    print(f"  mean distance {m.get('mean_distance_m', float('nan')):.1f} m, coverage "
          f"{m.get('coverage_final', float('nan')):.0%}, GOSPA {m.get('gospa_mean_m', float('nan')):.1f} m")
    print(f"  results in {out}/ (report.html, summary.json, timeseries.csv, figures/)")
    if summary.get("inputs_rejected"):
        per = "; ".join(f"{stream}: " + ", ".join(f"{reason} {n}" for reason, n in reasons.items())
                        for stream, reasons in summary["messages"]["dataplane_rejected"].items())
        print(f"usv-swarm run: warning: {summary['inputs_rejected']} data-plane inputs were rejected "
              f"({per}); results may be incomplete, see summary.json messages.dataplane_rejected",
              file=sys.stderr)
    if summary["status"] != "complete":
        print(f"usv-swarm run: {summary['status']}: {summary['reason']}", file=sys.stderr)
        print(f"  figures: usv-swarm plot {out}")
    return EXIT_CODES[summary["status"]]


def _compare(args: argparse.Namespace) -> int:
    import os

    from usv_swarm.compare import compare

    try:
        cfg = _load_mission(args.scenario, None)
    except (ConfigError, ValueError) as exc:
        print(f"usv-swarm compare: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"{cfg.name}-compare"
    workers = args.workers or max(1, (os.cpu_count() or 1))
    table = compare(cfg, args.seeds, out, workers, source=str(args.scenario))
    print((out / "comparison.md").read_text(), end="")
    print(f"usv-swarm compare: {len(table)} strategies x {args.seeds} seeds in {out}/")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    import os

    from usv_swarm.sweep import load_sweep, sweep

    try:
        spec = load_sweep(args.sweep)
    except (ConfigError, ValueError) as exc:
        print(f"usv-swarm sweep: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"{spec.name}-sweep"
    workers = args.workers or max(1, (os.cpu_count() or 1))
    stop_requested = _stop_on_signals()
    try:
        res = sweep(spec, out, workers, args.cluster, should_stop=stop_requested,
                    log=lambda line: print(line, flush=True))
    except OSError as exc:  # a cluster that cannot be reached
        print(f"usv-swarm sweep: {exc}", file=sys.stderr)
        return 2
    print(f"usv-swarm sweep: {res['ran']} ran, {res['skipped']} skipped, {len(res['failed'])} failed of "
          f"{res['total']}; results in {out}/ (results.csv, summary.csv, {'paired.csv, ' if spec.baseline else ''}"
          "figures/)", flush=True)
    for line in res["failed"]:
        print(f"  failed: {line}", file=sys.stderr)
    if res["interrupted"]:
        return 130
    return 1 if res["failed"] else 0


def _validate(args: argparse.Namespace) -> int:
    import yaml

    from bridge.config import to_dict

    try:
        cfg = _load_mission(args.scenario, None)
        _check_buildable(cfg, str(args.scenario))
    except (ConfigError, ValueError) as exc:
        print(f"usv-swarm validate: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    return 0


def _check_buildable(cfg, source: str) -> None:
    """Errors only the parts can find (per-boat lists against the fleet size, targets
    outside the area), without starting anything."""
    from autopilot_sim.world import World
    from bridge.rng import RngStreams

    n = len(cfg.fleet.resolved_boats())
    World(cfg.world, list(range(1, n + 1)), RngStreams(cfg.seed), source)


def _scenarios(args: argparse.Namespace) -> int:
    from usv_swarm.scenario_library import entries, library_dir, names

    if args.action == "show":
        if args.name.removesuffix(".yaml") not in names():
            print(f"usv-swarm scenarios: no packaged scenario '{args.name}' (packaged: {', '.join(names())})",
                  file=sys.stderr)
            return 2
        sys.stdout.write((library_dir() / f"{args.name.removesuffix('.yaml')}.yaml").read_text(encoding="utf-8"))
        return 0
    listed = entries()
    width = max(len(e.name) for e in listed)
    for e in listed:
        print(f"{e.name:<{width}}  {e.kind:<7}  {e.description}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from usv_swarm.figures import draw_run

    try:
        files = draw_run(args.run_dir)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        print(f"usv-swarm plot: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0


def _linkem(args: argparse.Namespace) -> int:
    from bridge.linkem import LinkModel
    from bridge.linkem_proxy import LinkemProxy

    try:
        source = str(args.link or "<command line>")
        base = load_yaml_mapping(args.link) if args.link else {}
        unknown = sorted(set(base) - {"both", "up", "down"})
        if unknown:
            raise ConfigError(source, ", ".join(map(str, unknown)), "unknown sections (expected both, or up and down)")
        for name, section in base.items():
            if section is not None and not isinstance(section, dict):
                raise ConfigError(source, name, f"must be a mapping of link-model fields (delay_s, loss_prob...), "
                                                f"got {section!r:.60}")
        over: dict = {k: v for k, v in (("delay_s", args.delay_s), ("jitter_s", args.jitter_s)) if v is not None}
        if args.jitter_s:
            over["jitter"] = "normal"
        if args.loss_prob is not None:
            over.update(loss="bernoulli", loss_prob=args.loss_prob)
        # the flags override the file's fields, and everything is checked by one loader
        up, down = (from_dict(LinkModel, {**(base.get(d, base.get("both")) or {}), **over}, source=source,
                              path=d if d in base or "both" not in base else "both")
                    for d in ("up", "down"))
        proxy = LinkemProxy(args.listen, args.forward, up, down, args.seed)
    except (ConfigError, EndpointError, ValueError, OSError) as exc:
        print(f"usv-swarm linkem: {exc}", file=sys.stderr)
        return 2
    stop_requested = _stop_on_signals()
    addr = proxy.listen_address
    print(f"usv-swarm linkem: {args.listen} -> {args.forward}" + (f" (listening on {addr[0]}:{addr[1]})" if addr else ""),
          flush=True)
    try:
        proxy.run(stop_requested)
    finally:
        print(proxy.report(), flush=True)
        proxy.close()
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="usv-swarm", description=__doc__)
    parser.add_argument("--version", action="version", version=f"usv-swarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    sitl = sub.add_parser("sitl", help="host N simulated ArduPilot-Rover boats over MAVLink",
                          description="Host N simulated boats; boat i has sysid i+1 and serves "
                                      "MAVLink on TCP base_port + 10*i (base port 0: free ports).")
    sitl.add_argument("--count", type=int, default=None, help="number of boats (default 1)")
    sitl.add_argument("--base-port", type=int, default=5760, help="TCP port of boat 1 (default 5760)")
    sitl.add_argument("--speedup", type=float, default=1.0, help="sim time per wall time (default 1)")
    sitl.add_argument("--scenario", default=None,
                      help="scenario file or packaged name, e.g. sitl_fleet (its fleet: section)")
    sitl.add_argument("--seed", type=int, default=None, help="scenario seed (default: scenario's or 1)")
    sitl.add_argument("--out", default=None, help="also send all boats' telemetry to this UDP "
                                                  "endpoint, e.g. udp:127.0.0.1:14550")
    sitl.add_argument("--state-dir", type=Path, default=None,
                      help="where each boat keeps the parameters changed over MAVLink, as "
                           "boat<N>/params.parm (default ./usv-swarm-state)")
    sitl.add_argument("--wipe", action="store_true",
                      help="forget the saved parameters first, like ardurover's -w")
    _add_dataplane_flags(sitl)
    sitl.set_defaults(func=_sitl)

    run = sub.add_parser("run", help="run a mission scenario and write its results",
                         description="Run SCENARIO (YAML) to its duration: boats, world, sensors, trackers "
                                     "and planners lock-step in one process over MAVLink; results go to --out.")
    run.add_argument("scenario", help="scenario file or packaged name, e.g. quickstart (usv-swarm scenarios)")
    run.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    run.add_argument("--out", type=Path, default=None, help="run directory (default runs/<name>-seed<seed>)")
    run.add_argument("--deploy", choices=["inprocess", "processes"], default="inprocess",
                     help="inprocess: one process, lock-step (default); processes: SITL host here, "
                          "planner process(es) apart, MAVLink over TCP, data plane over Zenoh, same results")
    run.add_argument("--planner-processes", type=int, default=None, metavar="N",
                     help="with --deploy processes and per-boat planning: run the boats' planners in N "
                          "processes, each holding consecutive boats (default: one process per boat); "
                          "same results")
    run.add_argument("--speedup", type=float, default=None,
                     help="pace sim time to the wall clock at this factor (default: lock-step, as fast as it goes)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--view", type=int, nargs="?", const=0, default=None, metavar="PORT",
                     help="serve the live view (report.html's page, filling in as the run goes) on "
                          "http://127.0.0.1:PORT/ (no PORT: a free one; the address is printed)")
    _add_dataplane_flags(run)
    run.set_defaults(func=_run)

    cmp_ = sub.add_parser("compare", help="the pattern comparison: every pattern and mixed over seeds",
                          description="Run SCENARIO with each search pattern (random_walk, spiral, lawnmower, "
                                      "cluster) and mixed, over --seeds seeds in parallel processes; write "
                                      "comparison.csv/.md (mean +- 95%% CI) and the per-pattern figure.")
    cmp_.add_argument("scenario", help="scenario file or packaged name, e.g. pattern_comparison")
    cmp_.add_argument("--seeds", type=int, default=5, help="seeds per strategy (default 5)")
    cmp_.add_argument("--out", type=Path, default=None, help="directory (default runs/<name>-compare)")
    cmp_.add_argument("--workers", type=int, default=None, help="parallel processes (default: CPU count)")
    cmp_.set_defaults(func=_compare)

    sw = sub.add_parser("sweep", help="a base scenario over a grid or list of changes, in parallel, resumable",
                        description="Run every scenario of SWEEP (YAML: base, set, grid, runs, seeds, metrics) "
                                    "not finished yet in --out, on local processes or a Dask cluster; write "
                                    "results.csv as runs finish, summary.csv (mean +- 95%% CI) and figures.")
    sw.add_argument("sweep", help="sweep file or packaged name, e.g. sweep_loss_latency")
    sw.add_argument("--out", type=Path, default=None, help="directory (default runs/<name>-sweep)")
    sw.add_argument("--workers", type=int, default=None, help="local parallel processes (default: CPU count)")
    sw.add_argument("--cluster", default=None,
                    help="run on the Dask distributed scheduler at this address, e.g. tcp://127.0.0.1:8786 "
                         "(--out on a filesystem the workers share)")
    sw.set_defaults(func=_sweep)

    lk = sub.add_parser("linkem", help="a link emulator between two MAVLink endpoints, in real time",
                        description="Forward --listen <-> --forward (UDP or TCP, both directions) through the "
                                    "link model: delay, jitter, loss... Prints per-direction counters when stopped.")
    lk.add_argument("--listen", required=True, help="e.g. udpin:127.0.0.1:14550 or tcpin:127.0.0.1:5770")
    lk.add_argument("--forward", required=True, help="e.g. udpout:127.0.0.1:14551 or tcp:127.0.0.1:5760")
    lk.add_argument("--delay-s", type=float, default=None, help="one-way delay, each direction")
    lk.add_argument("--jitter-s", type=float, default=None, help="normal jitter sigma")
    lk.add_argument("--loss-prob", type=float, default=None, help="Bernoulli loss probability")
    lk.add_argument("--seed", type=int, default=1)
    lk.add_argument("--link", type=Path, default=None,
                    help="YAML with `both:` or `up:`/`down:` link models (every LinkModel field)")
    lk.set_defaults(func=_linkem)

    val = sub.add_parser("validate", help="check a scenario and print it resolved",
                         description="Load SCENARIO, report the first error (file, field, value, expected), "
                                     "or print the scenario with every default filled in.")
    val.add_argument("scenario", help="scenario file or packaged name")
    val.set_defaults(func=_validate)

    scn = sub.add_parser("scenarios", help="list the packaged scenarios, or print one to copy and edit",
                         description="List the scenarios shipped with usv-swarm (name, kind, description); "
                                     "`scenarios show NAME` prints one, comments and all.")
    scn_sub = scn.add_subparsers(dest="action")
    show = scn_sub.add_parser("show", help="print one packaged scenario")
    show.add_argument("name", help="a packaged scenario's name, e.g. quickstart")
    scn.set_defaults(func=_scenarios)

    plot = sub.add_parser("plot", help="redraw the figures and report.html of a finished run",
                          description="Redraw RUN_DIR/figures/ (*.png, mission.gif) and RUN_DIR/report.html "
                                      "from the run's CSV and JSON files.")
    plot.add_argument("run_dir", type=Path)
    plot.set_defaults(func=_plot)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
