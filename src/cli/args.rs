//! The command line's clap definitions: every command and argument with its help text, typed
//! values (`ValueEnum`, ranged integers) so bad arguments are refused before any IO.

use super::version_text;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "kphi",
    version = version_text(),
    after_help = "Examples:\n  kphi run sweeps/quick.toml          submit a sweep and run it\n  kphi status                         what is queued, running, done\n  kphi query \"SELECT * FROM fig7_points\"\n  kphi analyse --campaign quick       re-fit curves, pool φ per parameter point\n  kphi fig7 --campaign quick --out fig7",
    about = "DEM penetration sweeps (Feng, Blumenfeld & Liu 2019) on an embedded kernel, kept in SQLite"
)]
pub(super) struct Cli {
    /// The job database.
    #[arg(long, global = true, default_value = "kphi.sqlite")]
    pub(super) db: PathBuf,
    #[command(subcommand)]
    pub(super) command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
pub(super) enum Format {
    Table,
    Csv,
    Json,
}

#[derive(Subcommand)]
pub(super) enum ReportCommand {
    /// Per varied knob of a one-at-a-time campaign: K_φ and φ per value (seed mean ± SE), Δ
    /// from the finest studied value (paired by replica where possible), resolved or not, wall
    /// time per job.
    Convergence {
        /// The campaign whose knobs were varied one at a time: NAME (in --db), NAME@FILE (in
        /// another database) or NAME@DIR (an export directory of `kphi export`, e.g.
        /// results/NAME); parts joined by '+' are merged, a job key already given by an earlier
        /// part being skipped.
        #[arg(long)]
        campaign: String,
        /// Fit every job's K_φ over this common window of its travel h̃ (in R), e.g. "0.8,1.6",
        /// from its stored curve, instead of its own automatic window; jobs whose curve does not
        /// cover it are left out and named.
        #[arg(long, conflicts_with = "k_window_hs")]
        k_window: Option<String>,
        /// As --k-window, in h_s (depth of the intruder bottom below the settled surface, in R),
        /// e.g. "1.0,2.0": for knobs that keep the immersion.
        #[arg(long)]
        k_window_hs: Option<String>,
    },
    /// The error of one run of each preset against its predicted wall time, from the knob
    /// tables of one-at-a-time campaigns, with the Pareto front.
    Budget {
        /// A campaign whose knobs were varied one at a time: NAME (in --db), NAME@FILE (another
        /// database) or NAME@DIR (an export directory), parts joined by '+' merged as one
        /// campaign; repeat for several. A knob varied in two is taken from the first.
        #[arg(long = "campaign", required = true)]
        campaigns: Vec<String>,
        /// Presets to budget, comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        presets: Vec<String>,
        /// Also name the cheapest preset whose E(K_φ) is at most this.
        #[arg(long)]
        error_budget: Option<f64>,
        /// Write budget.csv, budget.svg/.png and the caption here.
        #[arg(long)]
        out: Option<PathBuf>,
        /// K_φ of every job over this common window of h̃ (in R), as for `report convergence
        /// --k-window`.
        #[arg(long, conflicts_with = "k_window_hs")]
        k_window: Option<String>,
        /// K_φ of every job over this common window of h_s (in R), as for `report convergence
        /// --k-window-hs`.
        #[arg(long)]
        k_window_hs: Option<String>,
    },
    /// Per penetration job of a campaign: its time step, steps, dt·ω (largest, and the 99.9th
    /// percentiles of the grain–grain contacts), steps per contact half-period, overlap
    /// percentiles and the energy balance's residual — whether its integration can be trusted.
    Numerics {
        /// The campaign whose penetration jobs are listed.
        #[arg(long)]
        campaign: String,
    },
    /// How well the cost model predicts a campaign: each job and bed predicted by the model
    /// fitted to the database's other records, in CPU time and in wall time with the machine to
    /// itself, beside what it cost and how loaded it ran.
    Cost {
        /// The campaign whose jobs are checked.
        #[arg(long)]
        campaign: String,
    },
}

#[derive(Subcommand)]
pub(super) enum DbCommand {
    /// SQLite's integrity and foreign-key checks, and every bed and checkpoint file the
    /// database points to (present, checksum, kernel model); exit 1 on any finding.
    Check,
}

#[derive(Subcommand)]
pub(super) enum Command {
    /// Validate a sweep file and add its campaign and jobs to the database.
    Submit {
        /// The sweep file (TOML; see the README's "Sweep files").
        file: PathBuf,
        /// Accept a sweep larger than its max_jobs.
        #[arg(long)]
        force: bool,
        /// Validate and expand only; write nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Run queued jobs; with a sweep file, submit it first and run that campaign.
    Run {
        /// A sweep file to submit first (its campaign is then the one run).
        file: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
        /// With FILE: accept a sweep larger than its max_jobs.
        #[arg(long)]
        force: bool,
    },
    /// Reap stale leases and run what is queued (jobs restart from their checkpoints).
    Resume {
        #[command(flatten)]
        run: RunArgs,
    },
    /// Counts by state per campaign, failed jobs, time spent and estimated remaining.
    Status {
        /// Only this campaign (default: every campaign in the database).
        #[arg(long)]
        campaign: Option<String>,
    },
    /// Run one SQL statement on the database, opened read-only.
    Query {
        /// One read-only SQL statement, e.g. "SELECT * FROM fig7_points".
        sql: String,
        /// How the rows are printed.
        #[arg(long, value_enum, default_value = "table")]
        format: Format,
        /// Stop the query after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
        /// Rows shown by the table format (CSV and JSON stream every row).
        #[arg(long, default_value_t = 1000)]
        limit: usize,
    },
    /// Write CSV files of FDR curves, fits, results, links and energy balances (`kphi export`;
    /// `kphi report convergence/budget --campaign NAME@DIR` read them back), or the fields of
    /// one job as CSV and VTK (`kphi export fields JOB`, needs a run with `--field-grids`).
    Export {
        /// `fields` for the field grids of JOB; omitted: curves and fits.
        #[arg(value_enum)]
        what: Option<ExportWhat>,
        /// A job key or a unique prefix (with `fields`).
        job: Option<String>,
        /// Only this campaign's jobs (default: every job).
        #[arg(long)]
        campaign: Option<String>,
        /// Output folder (created if missing).
        #[arg(long, default_value = "export")]
        out: PathBuf,
    },
    /// Cancel queued and running jobs of a campaign or a job.
    Cancel {
        /// Every queued and running job of this campaign.
        #[arg(long)]
        campaign: Option<String>,
        /// A job key or a unique prefix.
        job: Option<String>,
    },
    /// Requeue failed jobs.
    Retry {
        /// Requeue the failed jobs.
        #[arg(long)]
        failed: bool,
        /// Requeue the cancelled jobs.
        #[arg(long)]
        cancelled: bool,
        /// Only this campaign's jobs.
        #[arg(long)]
        campaign: Option<String>,
    },
    /// Show what went into a job key.
    Explain {
        /// A job key or a unique prefix.
        job: String,
    },
    /// Reports over finished campaigns.
    Report {
        #[command(subcommand)]
        command: ReportCommand,
    },
    /// Maintenance of the database file.
    Db {
        #[command(subcommand)]
        command: DbCommand,
    },
    /// Re-run a job (bitwise, from its prepared bed) and write VTK snapshots of the grains and
    /// the intruder at chosen depths, for ParaView.
    Snapshot {
        /// A job key or a unique prefix.
        job: String,
        /// Depths, e.g. "2 mm,5 mm,10 mm" (bare numbers are metres).
        #[arg(long)]
        depths: String,
        /// Output folder (created if missing).
        #[arg(long, default_value = "snapshots")]
        out: PathBuf,
    },
    /// Recompute the fits of finished jobs from their stored FDR (no re-run): the linear
    /// steady-state fit and both readings of the unified fit.
    Analyse {
        /// Only this campaign's jobs (needed for the window settings, which are recorded on it).
        #[arg(long)]
        campaign: Option<String>,
        /// Also fit K_φ over a fixed range of h̃, e.g. "0.5,1.5", stored as method `manual`
        /// (the automatic fit is kept).
        #[arg(long)]
        fit_range: Option<String>,
        /// Fit K_φ over a fixed window of h_s (depth of the intruder bottom below the settled
        /// surface, in R), e.g. "1.0,2.0": method `window-hs`, recorded on the campaign as an
        /// analysis setting (needs --campaign).
        #[arg(long)]
        fit_window_hs: Option<String>,
        /// Pool each point's φ readings over a window of the intruder's travel h̃ = h/R, e.g.
        /// "1.5,2.5", instead of each job's own window (regime C, or the last third): every
        /// co-moving configuration is stored, so no re-run is needed. Recorded on the campaign
        /// (needs --campaign); configurations written before they carried depths are left out.
        #[arg(long)]
        phi_window: Option<String>,
    },
    /// The paper's Fig. 7 dataset: fig7_points.csv, theory_curve.csv, fig7.svg/.png (φ–K_φ points
    /// by study on the MALT curve) and Fig. 3-style FDR panels per study (fdr_<study>.svg/.png).
    Fig7 {
        /// Only this campaign's points (default: every campaign).
        #[arg(long)]
        campaign: Option<String>,
        /// Output folder (created if missing).
        #[arg(long, default_value = "fig7")]
        out: PathBuf,
        /// Also fit every job's K_φ over this common window of its travel h̃ (in R), e.g.
        /// "0.8,1.6", from its stored curve, and plot that K_φ instead of the automatic fit's
        /// (both are in fig7_points.csv); jobs whose curve does not cover it are not plotted.
        #[arg(long, conflicts_with = "k_window_hs")]
        k_window: Option<String>,
        /// As --k-window, in h_s (depth of the intruder bottom below the settled surface, in R).
        #[arg(long)]
        k_window_hs: Option<String>,
    },
    /// Triaxial element tests (jobs of a sweep with test = "triaxial"): a table per test, φ_cs
    /// extrapolated to I → 0 per study, material and σ₃, element_tests.csv, element_limits.csv
    /// and stress–strain and volumetric curves per study (element_<study>.svg/.png).
    Elements {
        /// Only this campaign's element tests (default: every campaign).
        #[arg(long)]
        campaign: Option<String>,
        /// Output folder (created if missing).
        #[arg(long, default_value = "elements")]
        out: PathBuf,
    },
    /// Figures of stored results (`kphi plot fields JOB`: the averaged co-moving field).
    Plot {
        #[command(subcommand)]
        what: PlotCommand,
    },
    /// The MALT theory curve K_φ(φ) (paper eqs 10–11) and its inverse.
    Theory {
        #[command(subcommand)]
        what: TheoryCommand,
    },
    /// Run campaigns on a Slurm cluster through job arrays (see the README's "Running on a
    /// cluster").
    Slurm {
        #[command(subcommand)]
        command: SlurmCommand,
    },
    /// One Slurm array task (what the generated sbatch script runs on a compute node; it never
    /// opens the main database).
    RunTask {
        /// The manifest written by `kphi slurm submit`.
        #[arg(long)]
        manifest: PathBuf,
        /// The array task index ($SLURM_ARRAY_TASK_ID).
        #[arg(long)]
        task: usize,
        /// Threads (default: $SLURM_CPUS_PER_TASK, else the manifest's cpus-per-task).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        threads: Option<u64>,
    },
    /// Throughput of the kernel on a settled bed.
    Bench {
        /// Grains of the settled bed (at least 10).
        #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(10..))]
        grains: u64,
        /// Steps timed.
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        /// Threads of the kernel's pool.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        threads: u64,
        /// Rolling model: own-spin (paper eq 4) or relative-cdt (LIGGGHTS).
        #[arg(long, value_enum, default_value = "own-spin")]
        rolling: RollingArg,
        /// Also write the settled bed as a LIGGGHTS data file (for benches/liggghts.sh); with
        /// --job, a directory for the phase's `<phase>.data` and `<phase>.vars`.
        #[arg(long)]
        export_lammps: Option<PathBuf>,
        /// Time a window of one phase of a real job instead of the bench bed: the preset's job
        /// (relative-cdt rolling) resumed from a cached state of that phase (--grains, --shape,
        /// --rolling and the contact options do not apply); `whole` times the job end to end
        /// from nothing (--steps does not apply; with --export-lammps the job is stepped once,
        /// untimed, and its events written as a LIGGGHTS replay `DIR/whole.in`).
        #[arg(long, value_enum)]
        job: Option<super::bench_job::JobPhase>,
        /// The preset whose job --job runs.
        #[arg(long, default_value = "reduced")]
        preset: String,
        /// With --job penetrate: also take the job's default field frames on their schedule
        /// (every d/2 of travel) and report their share of the stepping.
        #[arg(long)]
        field_frames: bool,
        /// Grain shape (--grains counts member spheres).
        #[arg(long, value_enum, default_value = "sphere")]
        shape: ShapeArg,
        /// Spheres of Gaussian diameters (sd 0.1 d, ±2σ): the kernel's per-grain-size path.
        #[arg(long)]
        polydisperse: bool,
        /// Keep the energy books (as every penetration does) during the timed steps: their cost,
        /// and the balance's residual over the steps.
        #[arg(long)]
        energy: bool,
        /// Time the steps with grain–grain friction μ = 0 (the settled bed keeps its packing).
        #[arg(long)]
        frictionless: bool,
        /// Take the general contact path even where a specialised one applies (to measure it).
        #[arg(long)]
        general: bool,
    },
}

#[derive(Subcommand)]
pub(super) enum PlotCommand {
    /// The averaged co-moving field of a job (or, with --pooled, of its parameter point over all
    /// done replicas): grain speed, and κ with the plastic zone, the κ_max band and the stagnant
    /// zone's outline (paper Fig. 5). Writes fields_*.svg/.png and a caption file.
    Fields {
        /// A job key or a unique prefix of one.
        job: String,
        /// Pool the replicas of the job's parameter point (same parameters but the seed).
        #[arg(long)]
        pooled: bool,
        /// The coarse-graining estimator of the field (gauss-w0.250d … gauss-w1.000d when the
        /// job ran with --field-sensitivity).
        #[arg(long, default_value = crate::pipeline::measurement::DEFAULT_ESTIMATOR)]
        estimator: String,
        /// Output folder.
        #[arg(long, default_value = "figures")]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
pub(super) enum TheoryCommand {
    /// K_φ for an internal friction angle (prints K alone on the last line).
    K {
        /// The internal friction angle φ in degrees.
        #[arg(long)]
        phi_deg: f64,
    },
    /// The friction angle in degrees for a steady-state gradient K (alone on the last line).
    Phi {
        /// The steady-state gradient K_φ (at least 1).
        #[arg(long)]
        k: f64,
    },
    /// A table of K_φ over φ = 0°, step, …, 50°.
    Curve {
        /// Step in φ, degrees.
        #[arg(long, default_value_t = 5.0)]
        step_deg: f64,
    },
}

#[derive(clap::Args, Clone)]
pub(super) struct RunArgs {
    /// Only this campaign's queued jobs (default: every queued job).
    #[arg(long)]
    pub(super) campaign: Option<String>,
    /// Worker tasks (jobs side by side); default: the number of cores.
    #[arg(long)]
    pub(super) workers: Option<usize>,
    /// Memory budget for running jobs, e.g. 8GiB (default 80 % of RAM).
    #[arg(long)]
    pub(super) max_memory: Option<String>,
    /// Seconds without heartbeat after which another run may reclaim a job.
    #[arg(long, default_value_t = 60.0)]
    pub(super) grace: f64,
    /// Keep the full coarse-grained (r, z) grids of every field frame in the database (≈1 MB a
    /// frame at `reduced` scale), for `kphi export fields`; κ summaries and φ are always kept.
    #[arg(long)]
    pub(super) field_grids: bool,
    /// Also coarse-grain the co-moving frames at w = d/4, 0.67 d and d, so φ's convergence in
    /// the width is measured (several times the cost of the default frames; never in a job key).
    #[arg(long)]
    pub(super) field_sensitivity: bool,
    /// Wall seconds between a running job's checkpoints (default 180; for crash tests). Results
    /// never depend on it.
    #[arg(long, hide = true, default_value_t = crate::pipeline::CHECKPOINT_INTERVAL.as_secs_f64())]
    pub(super) checkpoint_interval: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum ExportWhat {
    Fields,
}

/// `kphi bench --rolling`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum RollingArg {
    OwnSpin,
    RelativeCdt,
}

/// `kphi bench --shape`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum ShapeArg {
    Sphere,
    Dimer,
    Trimer,
}

#[cfg(test)]
mod help_tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every argument of every command says what it is for (hidden test-only flags aside).
    #[test]
    fn every_argument_has_help_text() {
        fn walk(command: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for arg in command.get_arguments() {
                let id = arg.get_id().as_str();
                if arg.is_hide_set() || id == "help" || id == "version" {
                    continue;
                }
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for sub in command.get_subcommands() {
                walk(sub, &format!("{path} {}", sub.get_name()), missing);
            }
        }
        let mut missing = Vec::new();
        walk(&Cli::command(), "kphi", &mut missing);
        assert!(missing.is_empty(), "arguments without help: {missing:?}");
    }
}

/// Where the Slurm settings come from, shared by `submit` and `resubmit`.
#[derive(clap::Args, Clone)]
pub(super) struct SlurmSubmitArgs {
    /// Only this campaign's queued jobs (default: every queued job).
    #[arg(long)]
    pub(super) campaign: Option<String>,
    /// Slurm partition.
    #[arg(long)]
    pub(super) partition: Option<String>,
    /// Slurm account.
    #[arg(long)]
    pub(super) account: Option<String>,
    /// Slurm quality of service.
    #[arg(long)]
    pub(super) qos: Option<String>,
    /// Time limit per task: `auto` (predicted × 1.5 + 7 min) or a Slurm time (minutes, HH:MM:SS, D-HH:MM:SS).
    #[arg(long)]
    pub(super) time: Option<String>,
    /// Memory per task: `auto` (largest job's estimate × 1.25 + 512 MiB) or a size (4000M, 16G).
    #[arg(long)]
    pub(super) mem: Option<String>,
    /// Cores per task (the kernel's threads; default 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub(super) cpus_per_task: Option<u64>,
    /// Jobs per task: `auto` (about 30 min of predicted work) or a number.
    #[arg(long)]
    pub(super) jobs_per_task: Option<String>,
    /// At most this many tasks of an array at once (`%M`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(super) throttle: Option<u64>,
    /// An extra `#SBATCH` line, e.g. `--sbatch-arg=--exclusive` (repeatable).
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub(super) sbatch_args: Vec<String>,
    /// Site defaults (TOML); default `kphi-slurm.toml` beside the database, if present.
    #[arg(long)]
    pub(super) site: Option<PathBuf>,
    /// The work directory on the shared file system (default: the site file's `work_dir`, else
    /// `<db>-slurm` beside the database).
    #[arg(long)]
    pub(super) work_dir: Option<PathBuf>,
    /// Seconds between a task's periodic checkpoints (default 180).
    #[arg(long)]
    pub(super) checkpoint_interval: Option<f64>,
    /// Keep the full coarse-grained grids of every field frame (as `kphi run --field-grids`).
    #[arg(long)]
    pub(super) field_grids: bool,
    /// Also measure φ's sensitivity to the coarse-graining width (as `kphi run --field-sensitivity`).
    #[arg(long)]
    pub(super) field_sensitivity: bool,
    /// Print the resolved settings, tasks, script and predicted times; write and submit nothing.
    #[arg(long)]
    pub(super) dry_run: bool,
}

/// Which campaign a Slurm command looks at, and where the Slurm commands are named.
#[derive(clap::Args, Clone)]
pub(super) struct SlurmTarget {
    /// Only this campaign (default: every campaign).
    #[arg(long)]
    pub(super) campaign: Option<String>,
    /// Site defaults (for the Slurm commands); default `kphi-slurm.toml` beside the database.
    #[arg(long)]
    pub(super) site: Option<PathBuf>,
}

#[derive(Subcommand)]
pub(super) enum SlurmCommand {
    /// Hand the queued jobs of a campaign to Slurm job arrays.
    Submit {
        #[command(flatten)]
        args: SlurmSubmitArgs,
    },
    /// Collect what came home, reconcile with Slurm, and count the jobs by state.
    Status {
        #[command(flatten)]
        target: SlurmTarget,
    },
    /// Validate and ingest the result files of finished tasks (idempotent).
    Collect {
        #[command(flatten)]
        target: SlurmTarget,
    },
    /// Poll, collect and reconcile until no dispatched job is left out.
    Wait {
        #[command(flatten)]
        target: SlurmTarget,
        /// Seconds between polls.
        #[arg(long, default_value_t = 10.0)]
        interval: f64,
        /// Give up after this many seconds (exit 3); default: wait for ever.
        #[arg(long)]
        timeout: Option<f64>,
        /// Wait until every dispatched job has its completion record, but ingest nothing.
        #[arg(long)]
        no_collect: bool,
    },
    /// Hand jobs back to Slurm: those that failed there, were lost, or were interrupted.
    Resubmit {
        /// Jobs that failed on the cluster (their failures are reset).
        #[arg(long)]
        failed: bool,
        /// Jobs whose task vanished without a record (node failure, TIMEOUT, OUT_OF_MEMORY).
        #[arg(long)]
        lost: bool,
        /// Jobs interrupted or cancelled there (they resume from their checkpoints).
        #[arg(long)]
        interrupted: bool,
        #[command(flatten)]
        args: SlurmSubmitArgs,
    },
    /// scancel the campaign's arrays; their running jobs checkpoint and go back to the queue.
    Cancel {
        #[command(flatten)]
        target: SlurmTarget,
    },
}
