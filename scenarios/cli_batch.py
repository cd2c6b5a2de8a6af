"""The ``eyesim`` commands over many runs, on the batch engine: sweep, study, ablation,
leaderboard, trajectories, budget, fig8, and report (a sweep folder's tables and figures
again)."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import typer

from .cli_common import (
    ADDRESS,
    BACKEND,
    DESIGNS,
    EYES,
    OVERWRITE,
    RESUME,
    SETS,
    WORKERS,
    app,
    backend_of,
    console,
    rerun_mode,
    run_batch,
    scenario_of,
    seeds_option,
    summary,
    sweep_filter,
    with_progress,
)


@app.command()
def sweep(trajectory: str = typer.Option("T1,T2", help="Trajectories, comma-separated."),
          spacing: str = typer.Option("S1,S2,S3", help="Spacings, comma-separated."),
          eye: str = typer.Option(",".join(EYES), help="Eyes, comma-separated."),
          cc: str = typer.Option("off,on", help="Curvature correction: off, on or both."),
          out: Path = typer.Option(Path("runs/sweep"), help="Output folder."),
          seed: int = typer.Option(None, help="Override every scenario's seed."),
          seeds: str = typer.Option(None, help="Monte Carlo: every configuration once per "
                                               "seed, N (seeds 0..N-1) or a list 0,1,2; "
                                               "Table 1 gives mean ± 95 % CI."),
          rerun: str = typer.Option("off", help="Rerun recordings: save, spawn or off."),
          world: str = typer.Option(None, help="realistic or ideal (default: the files')."),
          set_: list[str] = SETS,
          workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
          resume: bool = RESUME,
          overwrite: bool = OVERWRITE):
    """Seed 000's Table 1: T1/T2 x S1-S3 x CC off/on x both eyes, then report.md."""
    from .registration.report import write_report
    from .registration.sweep import parse_seeds, plan_runs
    from .registration.sweep import sweep as run_sweep
    from .registration.worlds import WORLDS

    if world is not None:
        if world not in WORLDS:
            raise typer.BadParameter(f"expected one of {', '.join(WORLDS)}, got {world!r}",
                                     param_hint="--world")
        set_ = [f'world="{world}"', *set_]
    many = None if seeds is None else parse_seeds(seeds)
    runs = plan_runs(sweep_filter(trajectory, spacing, eye, cc), seed, sets=set_, seeds=many)
    mode = rerun_mode(rerun)
    engine = backend_of(backend, workers, address)
    work = partial(run_sweep, out=out, rerun=mode, overwrite=overwrite, resume=resume)
    run_batch("sweep", runs, work, lambda rows: write_report(out), engine)


@app.command()
def study(scenario: Path = typer.Option(..., help="The scenario file to study."),
          vary: list[str] = typer.Option(..., help="KEY=V1,V2,...: the one key the study "
                                                   "varies, e.g. calibration.n_points=4,9,20."),
          set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                          "(repeatable)."),
          repeats: int = typer.Option(1, help="Seeds per value (seed, seed + 1, ...)."),
          seed: int = typer.Option(None, help="Override the scenario's seed."),
          out: Path = typer.Option(Path("runs/study"), help="Output folder."),
          workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
          resume: bool = RESUME,
          overwrite: bool = OVERWRITE):
    """One scenario, one key varied over values (and seeds): study.csv, study.md, study.png
    (e.g. seed 001's target error against the number of calibration points)."""
    from .overrides import parse_assignment
    from .study import plan_study, run_study, write_study_report

    if len(vary) > 1:
        raise typer.BadParameter(f"a study varies one key, got {len(vary)}: {', '.join(vary)}; "
                                 "fix the others with --set KEY=VALUE or run one study per key",
                                 param_hint="--vary")
    scn = scenario_of(scenario, seed, set_)
    key, values = parse_assignment(vary[0], many=True)
    runs = plan_study(scn, key, values, repeats)              # every scenario checked first
    engine = backend_of(backend, workers, address)
    work = partial(run_study, key=key, out=out, overwrite=overwrite, resume=resume)
    run_batch("study", runs, work, lambda rows: write_study_report(out, rows, key), engine)


@app.command()
def ablation(file: Path = typer.Argument(..., help="A registration scenario TOML file."),
             seeds: int = typer.Option(1, help="Seeds per variant (seed, seed + 1, ...)."),
             set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                             "(repeatable)."),
             seed: int = typer.Option(None, help="Override the scenario's seed."),
             out: Path = typer.Option(Path("runs/ablation"), help="Output folder."),
             workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
             resume: bool = RESUME,
             overwrite: bool = OVERWRITE):
    """The scenario in the ideal world, with each realistic effect alone, and in the
    realistic world: ablation.csv and ablation.md (true TRE, MFME, CD and its floor)."""
    from .registration.ablation import plan_ablation, run_ablation, write_ablation_report

    scn = scenario_of(file, seed, set_)
    if scn.kind != "registration":
        raise typer.BadParameter(f"expected a registration scenario, got kind {scn.kind!r}",
                                 param_hint="FILE")
    runs = plan_ablation(scn, seeds)
    engine = backend_of(backend, workers, address)
    work = partial(run_ablation, out=out, overwrite=overwrite, resume=resume)
    run_batch("ablation", runs, work,
              lambda rows: write_ablation_report(out, rows, scn.name), engine)


@app.command()
def leaderboard(methods: str = typer.Option(
                    "icp,icp_nocc,o3d_icp,gicp,fpfh_ransac,cpd",
                    help="Methods, comma-separated: icp (CC + ICP), icp_nocc, cpd, an "
                         "eyesim.methods entry point or package.module:function."),
                trajectory: str = typer.Option("T1,T2", help="Trajectories, comma-separated."),
                spacing: str = typer.Option("S1,S2,S3", help="Spacings, comma-separated."),
                eye: str = typer.Option(",".join(EYES), help="Eyes, comma-separated."),
                seeds: str = seeds_option("1"),
                set_: list[str] = SETS,
                out: Path = typer.Option(Path("runs/leaderboard"), help="Output folder."),
                workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
                resume: bool = RESUME,
                overwrite: bool = OVERWRITE):
    """Every method over Table 1's configurations, on the same acquisitions: leaderboard.csv,
    leaderboard.md (true TRE, MFME, CD and its floor, time; 95 % CI over seeds) and
    leaderboard.png."""
    from .registration.leaderboard import (
        plan_leaderboard,
        run_leaderboard,
        write_leaderboard_report,
    )
    from .registration.sweep import parse_seeds

    names = [m.strip() for m in methods.split(",") if m.strip()]
    flt = sweep_filter(trajectory, spacing, eye, "on")
    runs = plan_leaderboard(names, flt, parse_seeds(seeds), sets=set_)    # all checked first
    engine = backend_of(backend, workers, address)
    work = partial(run_leaderboard, out=out, overwrite=overwrite, resume=resume)
    run_batch("leaderboard", runs, work, lambda rows: write_leaderboard_report(out, rows), engine)


@app.command()
def trajectories(scenario: Path = typer.Option(
                     Path("scenarios/files/registration/model_eye_T1_S1.toml"),
                     help="The scenario whose eye, rig and world every design runs in."),
                 designs: str = typer.Option(",".join(DESIGNS), help="NAME:SPACING items, "
                                             "comma-separated: T1, T2, T3, R1 or a CSV path, "
                                             "at S1, S2 or S3."),
                 seeds: str = seeds_option("3"),
                 set_: list[str] = SETS,
                 out: Path = typer.Option(Path("runs/trajectories"), help="Output folder."),
                 workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
                 resume: bool = RESUME,
                 overwrite: bool = OVERWRITE):
    """Acquisition time against true TRE for the scan designs, over seeds: designs.csv,
    designs.md and designs.png."""
    from .registration.designs import parse_designs, plan_designs, run_designs, write_designs_report
    from .registration.sweep import parse_seeds

    runs = plan_designs(scenario_of(scenario, None, set_), parse_designs(designs),
                        parse_seeds(seeds))
    engine = backend_of(backend, workers, address)
    work = partial(run_designs, out=out, overwrite=overwrite, resume=resume)
    run_batch("trajectories", runs, work, lambda rows: write_designs_report(out, rows), engine)


@app.command()
def budget(files: list[Path] = typer.Argument(None, help="Targeting scenario files (default: "
                                                         "the shipped ones, both eyes)."),
           seeds: str = seeds_option("3"),
           set_: list[str] = SETS,
           out: Path = typer.Option(Path("runs/budget"), help="Output folder."),
           workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
           resume: bool = RESUME,
           overwrite: bool = OVERWRITE):
    """The error budget of targeting: each file with every error source, with each switched
    off in turn, and with all off, over seeds: budget.csv, budget.md and budget.png."""
    from .registration.sweep import parse_seeds
    from .shipped import TARGETING_FILES
    from .targeting.budget import plan_budget, run_budget, write_budget_report

    files = files or sorted(TARGETING_FILES.glob("*.toml"))
    scenarios = []
    for f in files:
        scn = scenario_of(f, None, set_)
        if scn.kind != "targeting":
            raise typer.BadParameter(f"{f}: expected a targeting scenario (kind = "
                                     f"\"targeting\"), got kind {scn.kind!r}",
                                     param_hint="FILES")
        scenarios.append((f.stem, scn))
    runs = plan_budget(scenarios, parse_seeds(seeds))               # every row checked first
    engine = backend_of(backend, workers, address)
    work = partial(run_budget, out=out, overwrite=overwrite, resume=resume)
    run_batch("budget", runs, work, lambda rows: write_budget_report(out, rows), engine)


@app.command()
def fig8(alpha: str = typer.Option("2,0.0003,0.00005", help="CPD alphas per µm², "
                                   "comma-separated; an [x,y,z] triple is per axis."),
         trajectory: str = typer.Option("T1", help="Trajectories, comma-separated."),
         spacing: str = typer.Option("S1", help="Spacings, comma-separated."),
         eye: str = typer.Option("model_eye", help="Eyes, comma-separated."),
         cc: str = typer.Option("off", help="CC under CPD: off or on (one value)."),
         set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                         "(repeatable)."),
         seed: int = typer.Option(None, help="Override every scenario's seed."),
         out: Path = typer.Option(Path("runs/fig8"), help="Output folder."),
         overwrite: bool = OVERWRITE):
    """Seed 000's Fig. 8: nonrigid CPD over alpha beside CC + ICP; alpha.md and a slice
    through the fovea per run."""
    from .overrides import parse_assignment
    from .registration.fig8 import plan_alpha, run_alpha, write_alpha_report
    from .registration.sweep import shipped

    _, alphas = parse_assignment(f"alpha={alpha}", many=True)
    flt = sweep_filter(trajectory, spacing, eye, cc)
    if len(flt.cc) != 1:
        raise typer.BadParameter("expected --cc off or --cc on (one value)", param_hint="--cc")
    scenarios = shipped(flt, seed, sets=set_)
    runs = plan_alpha(scenarios, alphas, flt.cc[0])                 # every value checked
    rows = with_progress("alpha", len(runs),
                          lambda progress: run_alpha(runs, out, progress=progress,
                                                     overwrite=overwrite))
    summary(rows, write_alpha_report(out, rows))


@app.command()
def report(folder: Path = typer.Argument(..., help="A sweep output folder.")):
    """Re-render report.md, table1.csv and the figures of a sweep folder."""
    from .batch import rebuild_table
    from .registration.report import write_report
    from .registration.sweep import COLUMNS

    try:
        if (folder / "sweep.csv").exists():         # every run folder present, also unlisted
            rebuild_table(folder, "sweep.csv", COLUMNS)
        console.print(f"wrote {write_report(folder)}")
    except FileNotFoundError as exc:
        raise typer.BadParameter(str(exc), param_hint="FOLDER") from None
