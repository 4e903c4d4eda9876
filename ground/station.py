"""``flynerf ground run``: the long-running ground station for one or many drones.

One process, one Zenoh session, one JSON5 config (see ``deploy/ground/station.json5``). For
every drone it names, the station ingests its frames into ``OUT/<drone>/data`` and runs the
two-flight mission in ``OUT/<drone>/`` (survey -> train -> candidates -> quality map ->
filter -> signed plan -> flight II -> train -> exports -> report), each drone on its own
thread. Stages that use this machine's CPU/GPU (training, rendering, scoring) take a shared
lock, ``parallel_jobs`` at a time, so that two drones' trainings do not halve each other.

It keeps going when one drone's mission fails (the reason goes to that drone's log and to
``OUT/station.json``) and when a mission ends (ingest goes on); SIGTERM or SIGINT stops it at
the next step — a training run checkpoints first — and a restart with the same config goes
on from the stages on disk. Logs: ``LOGS/station.log`` and ``LOGS/<drone>.log`` (rotated).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import logging.handlers
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import json5

from flynerf.shared.files import atomic_write
from flynerf.shared.signing import SigningKeyError, load_private_key
from flynerf.shared.zconfig import ZenohSettings, open_session

from .evaluator import Scorer, default_model_path
from .ingest import Ingest
from .mission import PRESETS, Mission, MissionConfig, MissionError, MissionStopped, place, preset
from .settings import SettingsError, check_values, replaced

__all__ = ["ConfigError", "DroneEntry", "StationConfig", "load_config", "Station"]

log = logging.getLogger("flynerf.station")


class ConfigError(ValueError):
    """The station config is wrong; the message says where."""


@dataclass(frozen=True)
class DroneEntry:
    id: str
    quality: str = "default"
    seed: int = 0
    survey_flight: str = "survey"
    plan_id: str = "plan1"
    plan_seq: int | None = None  #: None: the station's plan counter (OUT/plan_seq.json)
    geofence: tuple[float, ...] | None = None  #: x0,y0,z0,x1,y1,z1 (world ENU metres)
    roi: tuple[float, ...] | None = None
    look_at: tuple[float, ...] | None = None
    set: dict = field(default_factory=dict)  #: any MissionConfig field


@dataclass(frozen=True)
class StationConfig:
    station_id: str
    out: Path
    drones: tuple[DroneEntry, ...]
    logs: Path | None = None  #: default OUT/logs
    plan_key: Path | None = None  #: this station's Ed25519 private key ('flynerf keys new'; never the repository)
    evaluator: Path | None = None  #: default: the shipped model
    parallel_jobs: int = 1
    zenoh: dict = field(default_factory=dict)  #: config_file, mode, listen, connect, multicast_scouting
    status_every_s: float = 2.0
    rerun: str | None = None  #: live view of every drone: 'spawn', HOST:PORT or FILE.rrd (flynerf[rerun])

    @property
    def log_dir(self) -> Path:
        return self.logs or self.out / "logs"


_ZENOH_KEYS = {"config_file", "mode", "listen", "connect", "multicast_scouting"}


def _vec(where: str, v, n: int):
    if v is None:
        return None
    if not isinstance(v, (list, tuple)) or len(v) != n or not all(isinstance(x, (int, float)) for x in v):
        raise ConfigError(f"{where} must be a list of {n} numbers, got {v!r}")
    if n == 6 and not all(v[i] < v[i + 3] for i in range(3)):
        raise ConfigError(f"{where}: each low corner value must be below the high one, got {list(v)}")
    return tuple(float(x) for x in v)


def _known(where: str, body: dict, cls) -> None:
    names = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(body) - names)
    if extra:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(extra)} (known: {', '.join(sorted(names))})")


def _drone(i: int, body) -> DroneEntry:
    where = f"drones[{i}]"
    if not isinstance(body, dict):
        raise ConfigError(f"{where} must be an object, got {body!r}")
    _known(where, body, DroneEntry)
    if not isinstance(body.get("id"), str) or not body["id"] or "/" in body["id"] or "*" in body["id"]:
        raise ConfigError(f"{where}.id must be a drone id (no '/' or '*'), got {body.get('id')!r}")
    if body.get("quality", "default") not in PRESETS:
        raise ConfigError(f"{where}.quality must be one of {', '.join(PRESETS)}, got {body['quality']!r}")
    sets = body.get("set", {})
    if not isinstance(sets, dict):
        raise ConfigError(f"{where}.set must be an object of mission settings")
    try:
        sets = check_values(sets, MissionConfig, f"{where}.set", refuse=("drone_id", "station_id"), what="mission setting")
    except SettingsError as e:
        raise ConfigError(str(e)) from None
    try:
        replaced(MissionConfig(), sets)
    except ValueError as e:
        raise ConfigError(f"{where}.set: {e}") from None
    return DroneEntry(id=body["id"], quality=body.get("quality", "default"), seed=int(body.get("seed", 0)),
                      survey_flight=str(body.get("survey_flight", "survey")), plan_id=str(body.get("plan_id", "plan1")),
                      plan_seq=None if body.get("plan_seq") is None else int(body["plan_seq"]), geofence=_vec(f"{where}.geofence", body.get("geofence"), 6),
                      roi=_vec(f"{where}.roi", body.get("roi"), 6), look_at=_vec(f"{where}.look_at", body.get("look_at"), 3),
                      set=sets)


def load_config(path: str | Path) -> StationConfig:
    """Read and check a station config; relative paths are taken from the config's folder."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"station config {path} does not exist")
    try:
        body = json5.loads(path.read_text())
    except ValueError as e:
        raise ConfigError(f"station config {path} is not valid JSON5: {e}") from None
    if not isinstance(body, dict):
        raise ConfigError(f"station config {path} must be an object")
    _known(str(path), body, StationConfig)
    for k in ("station_id", "out", "drones"):
        if k not in body:
            raise ConfigError(f"{path}: {k!r} is required")
    if not isinstance(body["drones"], list) or not body["drones"]:
        raise ConfigError(f"{path}: drones must be a non-empty list")
    drones = tuple(_drone(i, d) for i, d in enumerate(body["drones"]))
    ids = [d.id for d in drones]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{path}: drone ids must be unique, got {ids}")
    z = body.get("zenoh", {})
    if not isinstance(z, dict) or set(z) - _ZENOH_KEYS:
        raise ConfigError(f"{path}: zenoh takes only {', '.join(sorted(_ZENOH_KEYS))}")
    if int(body.get("parallel_jobs", 1)) < 1:
        raise ConfigError(f"{path}: parallel_jobs must be at least 1")
    base = path.resolve().parent

    def p(v):
        return None if v is None else (Path(v) if Path(v).is_absolute() else base / v)

    if "config_file" in z:
        z = {**z, "config_file": str(p(z["config_file"]))}
    cfg = StationConfig(station_id=str(body["station_id"]), out=p(body["out"]), drones=drones, logs=p(body.get("logs")),
                        plan_key=p(body.get("plan_key")), evaluator=p(body.get("evaluator")),
                        parallel_jobs=int(body.get("parallel_jobs", 1)), zenoh=z,
                        status_every_s=float(body.get("status_every_s", 2.0)),
                        rerun=str(p(body["rerun"])) if str(body.get("rerun", "")).endswith(".rrd") else body.get("rerun"))
    if cfg.plan_key is not None and not cfg.plan_key.is_file():
        raise ConfigError(f"{path}: plan_key {cfg.plan_key} does not exist")
    if cfg.plan_key is not None:
        try:
            load_private_key(cfg.plan_key)
        except SigningKeyError as e:
            raise ConfigError(f"{path}: {e}") from None
    if cfg.evaluator is not None and not cfg.evaluator.is_file():
        raise ConfigError(f"{path}: evaluator {cfg.evaluator} does not exist")
    return cfg


def _mission_config(station: StationConfig, d: DroneEntry) -> MissionConfig:
    kw = dict(drone_id=d.id, station_id=station.station_id, seed=d.seed, survey_flight=d.survey_flight,
              plan_id=d.plan_id, plan_seq=d.plan_seq, plan_counter=str(station.out / "plan_seq.json"),
              **place(d.geofence, d.roi, d.look_at))
    return preset(d.quality, **{**kw, **d.set})


def _ingest_health(ingest) -> dict | None:
    """What ingest refused and what its threads caught and outlived (each loop goes on after an error)."""
    if ingest is None:
        return None
    st = ingest.stats.to_dict()
    return {k: st[k] for k in ("received", "written", "rejected", "rejected_by_reason", "fetch_failures", "thread_errors")}


def _file_logger(name: str, path: Path) -> logging.Logger:
    lg = logging.getLogger(f"flynerf.station.{name}")
    lg.setLevel(logging.INFO)
    if not any(isinstance(h, logging.handlers.RotatingFileHandler) and Path(h.baseFilename) == path.resolve()
               for h in lg.handlers):
        h = logging.handlers.RotatingFileHandler(path, maxBytes=10_000_000, backupCount=5)
        h.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        lg.addHandler(h)
    return lg


class _DroneRun:
    def __init__(self, entry: DroneEntry):
        self.entry = entry
        self.state = "starting"  # starting, running, done, failed, stopped
        self.mission = None
        self.ingest = None
        self.error = ""
        self.report = ""
        self.thread: threading.Thread | None = None


class Station:
    def __init__(self, cfg: StationConfig, say=print):
        self.cfg = cfg
        self.say = say
        self.stop = threading.Event()
        self.compute = threading.BoundedSemaphore(cfg.parallel_jobs)
        self.runs = {d.id: _DroneRun(d) for d in cfg.drones}
        self.view = None
        cfg.out.mkdir(parents=True, exist_ok=True)
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
        self.log = _file_logger("station", cfg.log_dir / "station.log")

    def _note(self, text: str, drone: str | None = None) -> None:
        (self.runs[drone].logger if drone else self.log).info(text)
        self.say(f"[{drone}] {text}" if drone else text)

    def status(self) -> dict:
        drones = {}
        for did, r in self.runs.items():
            st = r.ingest.statuses.get(did) if r.ingest else None
            m = r.mission
            drones[did] = {"state": r.state, "stage": m.current if m else None,
                           "stages_done": sorted(m.records) if m else [],
                           "frames": r.ingest.total_frames() if r.ingest else 0,
                           "drone_state": st.state if st else None, "drone_message": st.message if st else None,
                           "drone_link_errors": st.link_errors if st else None,
                           "ingest": _ingest_health(r.ingest), "error": r.error, "report": r.report}
        return {"station_id": self.cfg.station_id, "updated": time.time(), "drones": drones}

    def write_status(self) -> None:
        atomic_write(self.cfg.out / "station.json", json.dumps(self.status(), indent=1), fsync=False)

    def _run_drone(self, r: _DroneRun, session, scorer, key) -> None:
        d = r.entry
        try:
            mcfg = _mission_config(self.cfg, d)
            r.mission = Mission(self.cfg.out / d.id, mcfg, r.ingest, session, scorer, key,
                                say=lambda t: self._note(t, d.id), stop=self.stop, compute_lock=self.compute,
                                view=self.view)
            r.state = "running"
            result = r.mission.run()
            r.state, r.report = "done", str(self.cfg.out / d.id / result.get("report", "report.html"))
            self._note(f"mission done: report {r.report}", d.id)
        except MissionStopped as e:
            r.state, r.error = "stopped", str(e)
            self._note(f"stopped: {e}", d.id)
        except (MissionError, ValueError, KeyError, FileNotFoundError) as e:
            r.state, r.error = "failed", f"{type(e).__name__}: {e}"
            self._note(f"mission failed: {r.error}", d.id)
        except Exception as e:  # one drone's bug must not end the others' missions
            r.state, r.error = "failed", f"{type(e).__name__}: {e}"
            r.logger.exception("mission crashed")
            self.say(f"[{d.id}] mission crashed: {r.error}")

    def run(self, exit_when_done: bool = False) -> int:
        """Serve until stopped (or, with ``exit_when_done``, until every mission has ended);
        0 when every mission that ended, ended done."""
        c = self.cfg
        z = c.zenoh
        zs = ZenohSettings(mode=z.get("mode", "peer"), listen=list(z.get("listen", [])), connect=list(z.get("connect", [])),
                           multicast_scouting=bool(z.get("multicast_scouting", True)),
                           config_file=Path(z["config_file"]) if z.get("config_file") else None)
        scorer = Scorer(c.evaluator or default_model_path())
        key = load_private_key(c.plan_key) if c.plan_key else None
        if key is None:
            self._note("warning: no plan_key: plans go out unsigned and a drone that checks signatures refuses them")
        if c.rerun:
            from .liveview import LiveView  # rerun-sdk: an optional extra

            self.view = LiveView(c.rerun, name=c.station_id)
        with open_session(zs) as session:
            for did, r in self.runs.items():
                r.logger = _file_logger(did, c.log_dir / f"{did}.log")
                r.ingest = Ingest(session, c.out / did / "data", (did,),
                                  on_frame=self.view.frame if self.view else None).start()
                r.thread = threading.Thread(target=self._run_drone, args=(r, session, scorer, key), name=f"mission-{did}",
                                            daemon=True)
                r.thread.start()
                self._note(f"serving {did}: mission folder {c.out / did}")
            self._note(f"station {c.station_id} up: {len(self.runs)} drone(s), logs in {c.log_dir}")
            try:
                while not self.stop.wait(c.status_every_s):
                    self.write_status()
                    if exit_when_done and all(r.state in ("done", "failed") for r in self.runs.values()):
                        break
            finally:
                self.stop.set()
                for r in self.runs.values():
                    if r.thread is not None:
                        r.thread.join(timeout=60)
                for r in self.runs.values():
                    if r.ingest is not None:
                        r.ingest.stop()
                self.write_status()
                if self.view is not None:
                    self.view.close()
                self._note("station stopped")
        return 0 if all(r.state in ("done", "stopped") for r in self.runs.values()) else 1
