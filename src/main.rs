//! The `haulmon` command line: parses arguments and calls the library. See README.md.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use haulmon::config::Config;

#[derive(Parser)]
#[command(
    name = "haulmon",
    version,
    about = "Haul truck health and haul road monitoring from VIMS strut pressures"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Replay historical VIMS logs through all analyzers; write alerts, summary, rejected rows and a recording.
    Replay {
        /// Log files (CSV, replay-data/SCHEMA.md); any number, merged in time order.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Config file laid over the built-in defaults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder (default: a new `haulmon-replay-<UTC time>` folder in the current one).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout instead of the human table.
        #[arg(long)]
        json: bool,
        /// Predictor files from `haulmon fit`; each replaces the config's predictor for its model and state.
        #[arg(long = "predictors")]
        predictors: Vec<PathBuf>,
        /// Work-order database (SQLite): open orders for segments that need grading, verify done ones.
        #[arg(long)]
        orders: Option<PathBuf>,
    },
    /// Fit the seed's MLR strut-pressure model (eqs 4.28 / 4.29) for one truck model and load state.
    Fit {
        /// Log files, as for replay.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Truck model (a key of [truck_models]).
        #[arg(long)]
        model: String,
        /// Load state: loaded or empty.
        #[arg(long, value_parser = ["loaded", "empty"])]
        state: String,
        /// Gears to use, comma-separated (default: mlr.gears from the config; "all" for every gear).
        #[arg(long)]
        gears: Option<String>,
        /// Significance level for backward elimination.
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
        /// Keep every term of the full model.
        #[arg(long)]
        no_elimination: bool,
        /// Predictor file to write (TOML, loadable with `replay --predictors`).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the report as JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Run the multibody truck model on a generated ISO 8608 road (docs/MBD.md).
    Simulate {
        /// half (18-DOF seed model), dual (dual-tire interaction), full (bounce/pitch/roll, 4 struts), single-tire
        #[arg(long, default_value = "half")]
        model: String,
        #[arg(long, default_value = "797F")]
        truck: String,
        #[arg(long, default_value_t = 100.0)]
        payload_pct: f64,
        /// ISO 8608 class, A to H.
        #[arg(long, default_value = "D")]
        road_class: String,
        #[arg(long, default_value_t = 57.0)]
        speed_kmh: f64,
        #[arg(long, default_value_t = 100.0)]
        length_m: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Dual-tire interaction weights of the outer and inner rear tire (model dual).
        #[arg(long, default_value_t = 1.0)]
        alpha: f64,
        #[arg(long, default_value_t = 1.0)]
        beta: f64,
        /// Payload centre of gravity ahead of / left of the chassis centre, m.
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        cg_forward_m: f64,
        #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
        cg_left_m: f64,
        /// Newmark time step, s.
        #[arg(long, default_value_t = 5e-4)]
        dt: f64,
        #[arg(long, default_value = "seed")]
        road_section: String,
        /// Harmonics of the road profile.
        #[arg(long, default_value_t = 2000)]
        harmonics: usize,
        /// Write a time series (CSV, every 10 steps) to this file.
        #[arg(long)]
        series: Option<PathBuf>,
        /// Comma-separated payload percentages: print the sweep table instead (seed Table 4.8: 0,80,...,120).
        #[arg(long)]
        sweep_payload: Option<String>,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Physics-based synthetic fleet logs with ground truth (docs/SYNTH.md).
    Synth {
        /// Number of trucks, taken in order from the configured fleet (ignored with --ids).
        #[arg(long, default_value_t = 15)]
        trucks: usize,
        /// Comma-separated equipment ids from the configured fleet, instead of --trucks.
        #[arg(long)]
        ids: Option<String>,
        #[arg(long, default_value_t = 31)]
        days: u32,
        /// Site description (routes, roughness, payload, faults); default: config/site.toml, built in.
        #[arg(long)]
        site: Option<PathBuf>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// First day, YYYY-MM-DD.
        #[arg(long, default_value = "2019-07-01")]
        start: String,
        /// One file per truck instead of one per truck per day.
        #[arg(long)]
        single_file: bool,
        /// Operating hours a day, overriding the site's hours_per_day.
        #[arg(long)]
        hours: Option<f64>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Road response to a tire load: layered elastic theory (docs/ROAD.md).
    Road {
        /// A [road_sections] name.
        #[arg(long, default_value = "seed")]
        section: String,
        /// Layers instead of a named section, top down: `t:E:nu[:rho:c:phi:psi],...` (m, MPa, -, kg/m³,
        /// kPa, degrees); fe-mc needs all seven fields per layer.
        #[arg(long, conflicts_with = "section")]
        layers: Option<String>,
        /// Tire load, kN (default: --dfc x the truck's maximum static tire load).
        #[arg(long)]
        load_kn: Option<f64>,
        #[arg(long, default_value_t = 1.0)]
        dfc: f64,
        #[arg(long, default_value = "797F")]
        truck: String,
        #[arg(long, default_value_t = 820.0)]
        inflation_kpa: f64,
        /// Centre distance of a second tire of a dual set, m.
        #[arg(long)]
        dual_spacing_m: Option<f64>,
        /// Haul road category for the limiting vertical strain (seed Table 2.1): I, II or III.
        #[arg(long, default_value = "II")]
        category: String,
        /// A rigid base under the last layer instead of an elastic half-space.
        #[arg(long)]
        rigid_bottom: bool,
        /// layered (Burmister), fe-elastic or fe-mc (3-D finite elements, elastic or Mohr-Coulomb).
        #[arg(long, default_value = "layered")]
        method: String,
        /// Finite-element mesh: coarse, medium or fine (0.6 / 0.3 / 0.15 m elements under the tire, graded
        /// away from it) or uniform (0.3 m everywhere, as the seed's own mesh).
        #[arg(long, default_value = "medium")]
        mesh: String,
        /// Finite elements: the road block modelled, length along the road and width, m.
        #[arg(long, default_value_t = 100.0)]
        length_m: f64,
        #[arg(long, default_value_t = 15.0)]
        width_m: f64,
        /// Finite elements: far sides and bottom `fixed` (seed 5.7) or on `rollers`.
        #[arg(long, default_value = "fixed")]
        sides: String,
        /// Finite elements: contact patch `circle` or `rectangle`.
        #[arg(long, default_value = "circle")]
        patch: String,
        /// Finite elements: linear solver `auto`, `cholesky` or `pcg`.
        #[arg(long, default_value = "auto")]
        solver: String,
        /// Finite elements: the direct solver's elimination order, `nested-dissection` or `amd`.
        #[arg(long, default_value = "nested-dissection")]
        ordering: String,
        /// Finite elements: write the field as a VTK unstructured grid (.vtu) for ParaView.
        #[arg(long)]
        vtu: Option<PathBuf>,
        /// Run once per value and print a table: NAME=V1,V2,... with NAME wearing-e, base-e, subbase-e,
        /// subgrade-e (MPa) or payload (% of rated).
        #[arg(long)]
        sweep: Option<String>,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Send logs as a live stream over iceoryx2 shared memory, for `haulmon run` (docs/LIVE.md).
    Publish {
        /// Log files, as for replay (same checks; rejected rows are counted, not sent).
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// realtime (the samples' own pace), Nx (N times that), N/s (samples per second) or max.
        #[arg(long, default_value = "realtime")]
        rate: String,
        /// Service prefix (default: live.service_prefix); names are PREFIX/SITE/samples, ...
        #[arg(long)]
        service: Option<String>,
        /// Samples per batch (at most live.max_batch_samples).
        #[arg(long, default_value_t = 256)]
        batch: usize,
        /// Seconds to wait for a subscriber before giving up (also after it went away).
        #[arg(long, default_value_t = 60.0)]
        wait_s: f64,
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The live daemon: receive samples over iceoryx2, analyse them as replay does, write and publish
    /// alerts, serve Prometheus metrics; crash-safe (docs/LIVE.md). Stops cleanly on SIGINT/SIGTERM.
    Run {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder (default: live.out_dir).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Service prefix (default: live.service_prefix).
        #[arg(long)]
        service: Option<String>,
        /// Predictor files from `haulmon fit`, as for replay.
        #[arg(long = "predictors")]
        predictors: Vec<PathBuf>,
        /// Work-order database (SQLite), updated with every report (live.report_interval_minutes).
        #[arg(long)]
        orders: Option<PathBuf>,
    },
    /// Serve a replay's segments, alerts and work orders over HTTP: JSON API, Server-Sent Events and a
    /// dashboard (docs/SEGMENTS.md).
    Serve {
        /// A `haulmon replay` output folder.
        #[arg(long)]
        out: PathBuf,
        /// The work-order database (created if absent).
        #[arg(long)]
        orders: PathBuf,
        /// Address to listen on; anything but loopback needs --token.
        #[arg(long, default_value = "127.0.0.1:8642")]
        bind: std::net::SocketAddr,
        /// Required of every request (Authorization: Bearer TOKEN, or ?token=TOKEN).
        #[arg(long)]
        token: Option<String>,
    },
    /// Grading work orders in a SQLite file (docs/SEGMENTS.md).
    Orders {
        /// The work-order database, as given to `replay --orders`.
        #[arg(long)]
        db: PathBuf,
        #[command(subcommand)]
        action: OrdersAction,
    },
    /// Configuration.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Write statistical (not physics-based) sample logs, as shipped in replay-data/.
    GenLog {
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Number of trucks, taken in order from the configured fleet (ignored with --ids).
        #[arg(long, default_value_t = 3)]
        trucks: usize,
        /// Comma-separated equipment ids from the configured fleet, instead of --trucks.
        #[arg(long)]
        ids: Option<String>,
        #[arg(long, default_value_t = 2)]
        days: u32,
        /// Operating hours per day, from 06:00 local.
        #[arg(long, default_value_t = 12.0)]
        hours: f64,
        /// First day, YYYY-MM-DD.
        #[arg(long, default_value = "2019-07-01")]
        start: String,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Share of rows corrupted on purpose, to exercise rejection.
        #[arg(long, default_value_t = 0.0)]
        bad_row_rate: f64,
        /// Comma-separated equipment ids that load off-centre (heavy right rear).
        #[arg(long, default_value = "")]
        imbalanced: String,
        /// One file per truck instead of one per truck per day.
        #[arg(long)]
        single_file: bool,
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum OrdersAction {
    /// List the active orders (all with --all).
    List {
        #[arg(long)]
        all: bool,
        #[arg(long)]
        json: bool,
    },
    /// The crew has seen order ID.
    Ack {
        id: i64,
        /// When (RFC 3339, e.g. 2019-07-02T06:00:00Z); default now.
        #[arg(long)]
        at: Option<String>,
    },
    /// Segment of order ID graded at --at (RFC 3339; default now); the next passes verify it.
    Done {
        id: i64,
        #[arg(long)]
        at: Option<String>,
    },
    /// The state changes of order ID.
    History { id: i64 },
}

#[derive(Subcommand)]
enum ConfigAction {
    /// Print the built-in default configuration (TOML).
    PrintDefault,
    /// Check a config file; prints `ok` or the first problem with its key.
    Check { file: PathBuf },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("HAULMON_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("haulmon: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Replay {
            logs,
            config,
            out,
            json,
            predictors,
            orders,
        } => {
            let config = Config::load(config.as_deref())?;
            let mut fitted = Vec::new();
            for f in &predictors {
                fitted.extend(haulmon::config::load_predictor_file(f)?);
            }
            let out_dir = out.unwrap_or_else(default_out_dir);
            let outputs = haulmon::pipeline::replay(
                &config,
                &logs,
                &haulmon::pipeline::ReplayOptions {
                    out_dir: out_dir.clone(),
                    progress: true,
                    predictors: fitted,
                },
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&outputs.summary)?);
            } else {
                print!("{}", outputs.summary.human());
                if !outputs.segments.is_empty() {
                    print!(
                        "\nworst segments by grading priority:{}",
                        haulmon::analyze::segments::worst_table(&outputs.segments, 10)
                    );
                    print!(
                        "\nsegments taking structural damage fastest:{}",
                        haulmon::analyze::segments::structural_table(&outputs.segments, 5)
                    );
                }
                println!("outputs in {}", out_dir.display());
            }
            if let Some(db) = &orders {
                let mut store = haulmon::orders::Store::open(db)?;
                let policy = haulmon::orders::Policy::from_config(&config);
                let changes = haulmon::orders::reconcile(&store.all()?, &outputs.segments, &policy);
                store.apply(&changes)?;
                // On stderr with --json, so stdout stays one JSON document.
                let text = format!(
                    "work orders ({}): {} change(s)\n{}",
                    db.display(),
                    changes.len(),
                    haulmon::orders::describe(&changes)
                );
                if json {
                    eprint!("{text}");
                } else {
                    print!("\n{text}");
                }
            }
            for f in &outputs.summary.unusable_files {
                eprintln!(
                    "haulmon: warning: {} is not a usable log ({}); its lines are in rejected.csv",
                    f.file, f.reason
                );
            }
            Ok(())
        }
        Command::Fit {
            logs,
            model,
            state,
            gears,
            alpha,
            no_elimination,
            out,
            config,
            json,
        } => {
            let config = Config::load(config.as_deref())?;
            let gears = match gears.as_deref() {
                None => None,
                Some("all") => Some(Vec::new()),
                Some(list) => Some(
                    split_list(list)
                        .iter()
                        .map(|g| {
                            g.parse::<i8>()
                                .with_context(|| format!("--gears: `{g}` is not a gear number"))
                        })
                        .collect::<anyhow::Result<Vec<_>>>()?,
                ),
            };
            anyhow::ensure!(
                alpha > 0.0 && alpha < 1.0,
                "--alpha must be between 0 and 1"
            );
            let state = if state == "loaded" {
                haulmon::sample::LoadState::Loaded
            } else {
                haulmon::sample::LoadState::Empty
            };
            let report = haulmon::fit::fit_logs(
                &config,
                &logs,
                &haulmon::fit::FitOptions {
                    truck_model: model.clone(),
                    state,
                    gears,
                    alpha,
                    eliminate: !no_elimination,
                },
            )?;
            let out = out.unwrap_or_else(|| {
                PathBuf::from(format!("predictor-{model}-{}.toml", state.as_str()))
            });
            let file = haulmon::models::predictor::PredictorFile {
                predictors: vec![report.predictor.clone()],
            };
            std::fs::write(&out, toml::to_string_pretty(&file)?)
                .with_context(|| format!("cannot write {}", out.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.human());
                println!("predictor written to {}", out.display());
            }
            Ok(())
        }
        Command::Simulate {
            model,
            truck,
            payload_pct,
            road_class,
            speed_kmh,
            length_m,
            seed,
            alpha,
            beta,
            cg_forward_m,
            cg_left_m,
            dt,
            road_section,
            harmonics,
            series,
            sweep_payload,
            config,
            json,
        } => {
            let config = Config::load(config.as_deref())?;
            let model = haulmon::simulate::ModelChoice::parse(&model).with_context(|| {
                format!("--model `{model}` is not half, dual, full or single-tire")
            })?;
            let opts = haulmon::simulate::SimulateOptions {
                model,
                truck,
                payload_pct,
                road_class,
                speed_kmh,
                length_m,
                seed,
                alpha,
                beta,
                cg_forward_m,
                cg_left_m,
                dt_s: dt,
                road_section,
                dx_m: 0.05,
                harmonics,
                record_every: if series.is_some() { 10 } else { 0 },
            };
            if let Some(list) = sweep_payload {
                let pcts = split_list(&list)
                    .iter()
                    .map(|p| {
                        p.parse::<f64>()
                            .with_context(|| format!("--sweep-payload: `{p}` is not a number"))
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?;
                let rows = haulmon::simulate::sweep(&config, &opts, &pcts)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&rows)?);
                } else {
                    print!("{}", haulmon::simulate::sweep_table(&rows));
                }
                return Ok(());
            }
            let report = haulmon::simulate::simulate(&config, &opts)?;
            if let Some(path) = series {
                let csv = report
                    .series_csv()
                    .context("this model records no time series")?;
                std::fs::write(&path, csv)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.human());
            }
            Ok(())
        }
        Command::Synth {
            trucks,
            ids,
            days,
            site,
            seed,
            start,
            single_file,
            hours,
            out,
            config,
        } => {
            let config = Config::load(config.as_deref())?;
            let site = match site {
                None => haulmon::synth::site::Site::default_site(),
                Some(p) => {
                    let text = std::fs::read_to_string(&p)
                        .with_context(|| format!("cannot read site file {}", p.display()))?;
                    haulmon::synth::site::Site::parse(&text, &p.display().to_string())
                        .map_err(anyhow::Error::msg)?
                }
            };
            let mut site = site;
            if let Some(h) = hours {
                anyhow::ensure!(h > 0.0 && h <= 24.0, "--hours must be in (0, 24]");
                site.hours_per_day = h;
            }
            let start = parse_date(&start)
                .with_context(|| format!("--start `{start}` is not YYYY-MM-DD"))?;
            let trucks: Vec<String> = match ids {
                Some(list) => split_list(&list),
                None => {
                    anyhow::ensure!(
                        trucks >= 1 && trucks <= config.fleet.len(),
                        "--trucks must be 1 to {} (the configured fleet)",
                        config.fleet.len()
                    );
                    config.fleet.keys().take(trucks).cloned().collect()
                }
            };
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create {}", out.display()))?;
            let t0 = std::time::Instant::now();
            let report = haulmon::synth::generate(
                &config,
                &site,
                &haulmon::synth::SynthSpec {
                    trucks,
                    days,
                    start,
                    seed,
                    file_per_day: !single_file,
                },
                &out,
            )?;
            eprintln!(
                "wrote {} rows ({} hidden by dropouts) in {} files, {} haul cycles, {} gradings, ground truth in {} ({:.1} s)",
                report.rows,
                report.dropped_rows,
                report.files.len(),
                report.cycles,
                report.gradings,
                report.truth_dir,
                t0.elapsed().as_secs_f64()
            );
            Ok(())
        }
        Command::Road {
            mut section,
            layers,
            load_kn,
            dfc,
            truck,
            inflation_kpa,
            dual_spacing_m,
            category,
            rigid_bottom,
            method,
            mesh,
            length_m,
            width_m,
            sides,
            patch,
            solver,
            ordering,
            vtu,
            sweep,
            config,
            json,
        } => {
            let method = haulmon::road::Method::parse(&method).map_err(anyhow::Error::msg)?;
            anyhow::ensure!(
                vtu.is_none() || method != haulmon::road::Method::Layered,
                "--vtu needs a finite-element method (fe-elastic or fe-mc)"
            );
            let mut config = Config::load(config.as_deref())?;
            if let Some(spec) = layers {
                let custom = haulmon::road::parse_layers(&spec).map_err(anyhow::Error::msg)?;
                section = "--layers".to_string();
                config.road_sections.insert(section.clone(), custom);
            }
            let options = haulmon::road::RoadOptions {
                section,
                load_kn,
                dfc,
                truck,
                inflation_kpa,
                dual_spacing_m,
                category,
                rigid_bottom,
                method,
                fe: haulmon::road::FeOptions {
                    mesh,
                    length_m,
                    width_m,
                    sides,
                    patch,
                    solver,
                    ordering,
                },
            };
            if let Some(spec) = sweep {
                anyhow::ensure!(
                    vtu.is_none(),
                    "--vtu writes one field; leave it out of a --sweep"
                );
                let (name, list) = spec
                    .split_once('=')
                    .with_context(|| format!("--sweep `{spec}`: expected NAME=V1,V2,..."))?;
                let parameter =
                    haulmon::road::SweepParameter::parse(name).map_err(anyhow::Error::msg)?;
                let values = list
                    .split(',')
                    .map(|v| {
                        v.trim()
                            .parse::<f64>()
                            .with_context(|| format!("--sweep: `{v}` is not a number"))
                    })
                    .collect::<anyhow::Result<Vec<f64>>>()?;
                let rows = haulmon::road::sweep(&config, &options, parameter, &values)
                    .map_err(anyhow::Error::msg)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&rows)?);
                } else {
                    print!("{}", haulmon::road::sweep_table(name, &rows));
                }
                return Ok(());
            }
            let analysis = haulmon::road::analyse(&config, &options).map_err(anyhow::Error::msg)?;
            if let (Some(path), Some(field)) = (&vtu, &analysis.field) {
                haulmon::sink::vtu::write_file(path, field)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            let report = analysis.report;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.human());
            }
            Ok(())
        }
        Command::Publish {
            logs,
            rate,
            service,
            batch,
            wait_s,
            config,
        } => {
            let config = Config::load(config.as_deref())?;
            let rate = rate
                .parse::<haulmon::live::publish::Rate>()
                .map_err(|e| anyhow::anyhow!("--rate {e}"))?;
            anyhow::ensure!(
                wait_s.is_finite() && wait_s >= 0.0,
                "--wait-s must be 0 or more"
            );
            let report = haulmon::live::publish::publish(
                &config,
                &logs,
                &haulmon::live::publish::PublishOptions {
                    rate,
                    batch,
                    prefix: service,
                    wait_for_subscriber: std::time::Duration::from_secs_f64(wait_s),
                },
            )?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }
        Command::Run {
            config,
            out,
            service,
            predictors,
            orders,
        } => {
            let config = Config::load(config.as_deref())?;
            let mut fitted = Vec::new();
            for f in &predictors {
                fitted.extend(haulmon::config::load_predictor_file(f)?);
            }
            let report = haulmon::live::daemon::run(
                &config,
                &haulmon::live::daemon::RunOptions {
                    out_dir: out,
                    prefix: service,
                    predictors: fitted,
                    orders,
                },
            )?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }
        Command::Serve {
            out,
            orders,
            bind,
            token,
        } => {
            haulmon::serve::serve(
                haulmon::serve::ServeOptions {
                    out_dir: out,
                    orders_db: orders,
                    bind,
                    token,
                },
                |addr| {
                    // The first line of stdout, for scripts and tests that let the system pick the port.
                    println!("listening on http://{addr}/");
                    use std::io::Write as _;
                    let _ = std::io::stdout().flush();
                },
            )
            .map_err(anyhow::Error::msg)?;
            Ok(())
        }
        Command::Orders { db, action } => {
            anyhow::ensure!(
                db.exists(),
                "{}: no work-order database (replay --orders creates it)",
                db.display()
            );
            let store = haulmon::orders::Store::open(&db)?;
            let at_ms = |at: Option<String>| -> anyhow::Result<i64> {
                Ok(match at {
                    None => jiff::Timestamp::now().as_millisecond(),
                    Some(t) => t
                        .parse::<jiff::Timestamp>()
                        .with_context(|| {
                            format!("--at `{t}`: expected RFC 3339, e.g. 2019-07-02T06:00:00Z")
                        })?
                        .as_millisecond(),
                })
            };
            match action {
                OrdersAction::List { all, json } => {
                    let list: Vec<_> = store
                        .all()?
                        .into_iter()
                        .filter(|o| all || o.state.active())
                        .collect();
                    if json {
                        println!("{}", serde_json::to_string_pretty(&list)?);
                    } else {
                        print!("{}", haulmon::orders::table(&list));
                    }
                }
                OrdersAction::Ack { id, at } => {
                    let o = store.acknowledge(id, at_ms(at)?)?;
                    print!("{}", haulmon::orders::table(&[o]));
                }
                OrdersAction::Done { id, at } => {
                    let o = store.done(id, at_ms(at)?)?;
                    print!("{}", haulmon::orders::table(&[o]));
                }
                OrdersAction::History { id } => {
                    store.get(id)?;
                    for (t, state, note) in store.history(id)? {
                        let when = jiff::Timestamp::from_millisecond(t)
                            .map_or_else(|_| t.to_string(), |t| format!("{t:.0}"));
                        println!("{when}  {state:<13} {note}");
                    }
                }
            }
            Ok(())
        }
        Command::Config { action } => match action {
            ConfigAction::PrintDefault => {
                print!("{}", haulmon::config::DEFAULT_TOML);
                Ok(())
            }
            ConfigAction::Check { file } => {
                Config::load(Some(&file))?;
                println!("ok: {}", file.display());
                Ok(())
            }
        },
        Command::GenLog {
            out,
            trucks,
            ids,
            days,
            hours,
            start,
            seed,
            bad_row_rate,
            imbalanced,
            single_file,
            config,
        } => {
            let config = Config::load(config.as_deref())?;
            let ids: Vec<String> = match ids {
                Some(list) => split_list(&list),
                None => config.fleet.keys().take(trucks).cloned().collect(),
            };
            let start = parse_date(&start)
                .with_context(|| format!("--start `{start}` is not YYYY-MM-DD"))?;
            let spec = haulmon::gen_log::GenSpec::for_fleet(
                &config,
                &ids,
                &split_list(&imbalanced),
                haulmon::gen_log::Schedule {
                    start,
                    days,
                    hours_per_day: hours,
                },
                seed,
                bad_row_rate,
                !single_file,
            )
            .map_err(anyhow::Error::msg)?;
            let (files, rows) = haulmon::gen_log::generate(&spec, &out)?;
            eprintln!(
                "wrote {rows} rows in {} files to {}",
                files.len(),
                out.display()
            );
            Ok(())
        }
    }
}

fn split_list(s: &str) -> Vec<String> {
    s.split(',')
        .map(str::trim)
        .filter(|x| !x.is_empty())
        .map(String::from)
        .collect()
}

fn parse_date(s: &str) -> Option<(i32, u32, u32)> {
    let d: jiff::civil::Date = s.parse().ok()?;
    Some((d.year() as i32, d.month() as u32, d.day() as u32))
}

fn default_out_dir() -> PathBuf {
    let now = jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%SZ")
        .to_string();
    PathBuf::from(format!("haulmon-replay-{now}"))
}
