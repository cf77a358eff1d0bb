"""What a generation run did: counts, throughput and every failure with its seed and message."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from crosshand.sim.generate.worker import EpisodeResult


@dataclass
class Summary:
    requested: int = 0  # episodes the config asks for (hands x tasks x episodes)
    already_complete: int = 0  # found complete on disk and skipped (resume)
    written: int = 0  # episodes this run wrote
    frames: int = 0  # frames in the episodes this run wrote
    sim_seconds: float = 0.0  # summed per-episode worker time
    wall_s: float = 0.0
    workers: int = 0
    backend: str = ""
    removed_temp: list[str] = field(default_factory=list)  # stale temp files of killed writers, deleted
    failures: list[dict[str, Any]] = field(default_factory=list)  # hand, task, index, seed, error
    # "<hand>/<task>": [episodes with any contact, episodes written]; contact means a particle within
    # the contact distance of a link (crosshand.sim.coupling.contact). Random interaction data is only
    # as good as the share of episodes that interact: a start pose or primitive range that misses
    # the object shows up here, not as an error
    contact: dict[str, list[int]] = field(default_factory=dict)  # this run's episodes only
    # the same over every complete episode of the dataset (earlier runs' too; sim profile: from the
    # files' contact datasets, so a resumed run reports the whole dataset beside its own part)
    contact_all: dict[str, list[int]] = field(default_factory=dict)
    # real profile, this run: "<hand>/<task>" -> object motion vs observation noise (signal_noise.py),
    # means over episodes in m and their ratios
    signal_noise: dict[str, dict[str, float]] = field(default_factory=dict)
    _signals: dict[str, list[Any]] = field(default_factory=dict, repr=False)

    LOW_CONTACT = 0.5  # below this share of touching episodes the summary warns
    LOW_SNR = 3.0  # below this episode motion / noise floor ratio the summary warns

    def add(self, results: list[EpisodeResult]) -> None:
        for r in results:
            self.sim_seconds += r.seconds
            if r.ok:
                self.written += 1
                self.frames += r.frames
                tally = self.contact.setdefault(f"{r.hand}/{r.task}", [0, 0])
                tally[0] += int(r.contact_frames > 0)
                tally[1] += 1
                if r.signal is not None:
                    from crosshand.sim.generate.signal_noise import summarise

                    key = f"{r.hand}/{r.task}"
                    self._signals.setdefault(key, []).append(r.signal)
                    self.signal_noise[key] = summarise(self._signals[key])
            else:
                self.failures.append({"hand": r.hand, "task": r.task, "index": r.index, "seed": r.seed,
                                      "error": r.error})

    def public(self) -> "Summary":
        """What the measured-domain data root may show: counts and timings, failures by episode and
        exception type only (a message can name a hidden value), no simulator contact tally (a
        real capture measures no contact)."""
        from dataclasses import replace

        return replace(self, failures=[{**f, "error": str(f.get("error", "")).split(":", 1)[0]} for f in self.failures],
                       contact={}, contact_all={}, signal_noise={}, _signals={})

    @property
    def complete(self) -> int:
        return self.already_complete + self.written

    @property
    def episodes_per_hour(self) -> float:
        return 3600.0 * self.written / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    def render(self, console: Any) -> None:
        """A rich table of the run, then one line per failure."""
        from rich.table import Table

        t = Table(title="crosshand generate", show_header=False)
        rows = [("episodes complete", f"{self.complete} / {self.requested}"),
                ("written by this run", str(self.written)), ("skipped (already complete)", str(self.already_complete)),
                ("failed", str(len(self.failures))), ("frames written", str(self.frames)),
                ("wall time", f"{self.wall_s:.1f} s"), ("throughput", f"{self.episodes_per_hour:.1f} episodes/h, "
                                                                     f"{self.frames_per_second:.2f} frames/s"),
                ("backend", f"{self.backend} ({self.workers} worker{'s' if self.workers != 1 else ''})")]
        if self.removed_temp:
            rows.append(("stale temp files removed", str(len(self.removed_temp))))
        tally = lambda d: ", ".join(f"{k} {a}/{n}" for k, (a, n) in sorted(d.items()))  # noqa: E731
        if self.contact:
            rows.append(("episodes with contact (this run)", tally(self.contact)))
        if self.contact_all and self.already_complete:
            rows.append(("episodes with contact (whole dataset)", tally(self.contact_all)))
        for k, sn in sorted(self.signal_noise.items()):
            rows.append((f"signal / noise {k}", f"object moves {1e3 * sn['motion']:.2f} mm per episode "
                         f"({1e3 * sn['step_motion']:.3f} mm per frame), observation noise {1e3 * sn['noise']:.2f} mm "
                         f"(Chamfer, frame 0 seen twice): SNR {sn['snr']:.2f} per episode, {sn['snr_step']:.3f} per frame"))
        for k, v in rows:
            t.add_row(k, v)
        console.print(t)
        for k, (a, n) in sorted((self.contact_all or self.contact).items()):
            if n and a < self.LOW_CONTACT * n:
                console.print(f"[yellow]{k}: only {a} of {n} episodes touched the object[/yellow] (start pose "
                              f"or primitive ranges miss it? see the env config's wrist_start and primitive bounds)")
        for k, sn in sorted(self.signal_noise.items()):
            if sn["snr"] < self.LOW_SNR:
                console.print(f"[yellow]{k}: the object moves only {sn['snr']:.2f} noise floors per episode[/yellow] "
                              f"(a co-training effect needs several: more camera points (domain.observe.count), "
                              f"less sensor noise, or longer / deeper primitives)")
        for f in self.failures:
            console.print(f"[red]failed[/red] {f['hand']}/{f['task']} #{f['index']} (seed {f['seed']}): {f['error']}")
