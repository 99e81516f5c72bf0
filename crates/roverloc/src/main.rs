//! The `roverloc` command line.
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::io::{self, BufWriter, Write};
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};
use roverloc::cli::frames::{self, CoordSystem, LocalKind};

/// Locate a Mars lander and rover and map the landing site (MER 2003 localization, as working software).
#[derive(Debug, Parser)]
#[command(name = "roverloc", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Mars reference systems: coordinates, rotation, local frames, the sun.
    #[command(subcommand)]
    Frames(FramesCommand),
    /// Simulate a scenario into a dataset with its ground truth.
    ///
    /// SCENARIO is a built-in name (quick, gusev-1km, meridiani-sand) or a path to a scenario RON
    /// file. Example: roverloc simulate quick --out target/quick-dataset
    Simulate {
        /// Built-in scenario name or scenario file.
        scenario: String,
        /// Output dataset directory (replaced when the simulation completes).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Use this seed instead of the scenario's (another site of the same kind).
        #[arg(long)]
        seed: Option<u64>,
    },
    /// Load and validate a dataset, run the pipeline's stages and write DIR/report.json.
    ///
    /// When the dataset has `truth/`, every stage is scored against it. Example:
    /// roverloc run target/validate/quick/dataset --out target/validate/quick/run
    Run {
        /// The dataset directory (holding dataset.ron).
        dataset: std::path::PathBuf,
        /// Output directory (created if needed).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Sites to map (DTM, orthophoto, mosaic): a number — the landing site, the last site,
        /// then the ones between in order — or `all`; without it, the landing site and the last.
        /// A site of a 1024² panorama takes about a minute on 2 cores.
        #[arg(long, value_parser = parse_map_sites)]
        map_sites: Option<MapSites>,
        /// The stereo calibration's vertical parallax in the maps: `correct` (fitted once per
        /// camera pair over each site's pairs and taken out before the final match), `estimate`
        /// (reported only) or `off`; without it, the mapping stage's default.
        #[arg(long, value_parser = parse_parallax_mode)]
        vertical_parallax: Option<mapping::stereo::ParallaxMode>,
    },
    /// Import real rover products (PDS3 labels, VICAR files, Mars 2020 raw-image JSON) into a dataset.
    ///
    /// Each product becomes one image with its camera model in the rover frame and the onboard pose
    /// of its label; a file that cannot be read is reported with the keyword at fault and the others
    /// are still imported. Example:
    /// roverloc import data/NRB_*.LBL data/NLB_*.LBL --out target/msl-dataset
    Import {
        /// Label (.LBL, .IMG with an attached label, VICAR) or metadata (.json) files.
        #[arg(required = true)]
        files: Vec<std::path::PathBuf>,
        /// Output dataset directory (replaced when the import completes).
        #[arg(long)]
        out: std::path::PathBuf,
        /// The dataset's name.
        #[arg(long, default_value = "imported")]
        name: String,
    },
    /// Camera models: figures, projection, back-projection, linearized images.
    #[command(subcommand)]
    Camera(CameraCommand),
    /// The lander position from the dataset's radio tracking (and orbital landmarks); no truth read.
    ///
    /// Example: roverloc radio target/validate/quick/dataset --json
    Radio {
        /// The dataset directory (holding dataset.ron).
        dataset: std::path::PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Dense disparity of a rectified pair (SGM + least-squares matching) as a float32 TIFF.
    ///
    /// LEFT and RIGHT are PNG, PGM/PPM or TIFF, 8 or 16 bit. Example:
    /// roverloc disparity im2.ppm im6.ppm --max-disparity 64 --out disp.tif --json
    Disparity {
        /// The left image of the rectified pair.
        left: std::path::PathBuf,
        /// The right image.
        right: std::path::PathBuf,
        /// Disparities searched: 0 .. N pixels.
        #[arg(long)]
        max_disparity: usize,
        /// The output TIFF (float32, NaN = no data).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Print a one-line JSON summary.
        #[arg(long)]
        json: bool,
        /// Skip the least-squares refinement (SGM's parabolic subpixel only).
        #[arg(long)]
        no_lsm: bool,
    },
    /// Sparse bundle adjustment of a BAL problem (Snavely cameras), reported as Ceres does.
    ///
    /// Example: roverloc bundle --bal ../shared/data/bal/problem-49-7776-pre.txt.bz2 --json
    Bundle {
        /// The BAL problem (.txt or .txt.bz2).
        #[arg(long)]
        bal: std::path::PathBuf,
        /// Print one JSON line (initial_cost, final_cost, iterations, solve_seconds, …).
        #[arg(long)]
        json: bool,
        /// Most LM iterations.
        #[arg(long, default_value_t = 50)]
        max_iterations: usize,
        /// Relative cost change that stops the solver.
        #[arg(long, default_value_t = 1e-6)]
        function_tolerance: f64,
        /// Reduced camera system factorisation: auto, dense or sparse.
        #[arg(long, default_value = "auto")]
        linear: String,
    },
}

#[derive(Debug, Subcommand)]
enum CameraCommand {
    /// Print a camera's figures as JSON: model type, frame, size, focal lengths, principal point, FOV, hc/vc/hs/vs.
    ///
    /// FILE is a PDS3 label or VICAR file, a Mars 2020 metadata JSON, or a camera RON (CameraSpec or
    /// CameraModel). Example: roverloc camera info NRB_701384494RAD_F0933408NCAM00200M1.LBL
    Info {
        /// The file holding the model.
        file: std::path::PathBuf,
    },
    /// Project `x y z` lines on stdin (the model's frame, metres) to `sample line` lines.
    Project {
        /// The file holding the model (as for `camera info`).
        #[arg(long)]
        model: std::path::PathBuf,
    },
    /// Back-project `sample line` lines on stdin to rays `ox oy oz dx dy dz`.
    Unproject {
        /// The file holding the model (as for `camera info`).
        #[arg(long)]
        model: std::path::PathBuf,
    },
    /// Resample a product's image to the linear (CAHV) model of its camera; prints the linear model's figures.
    Linearize {
        /// A PDS3 label / VICAR file or a Mars 2020 metadata JSON (its image is read through it).
        file: std::path::PathBuf,
        /// The output PNG.
        #[arg(long)]
        out: std::path::PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum FramesCommand {
    /// Convert coordinates read from stdin, one point per line (three numbers, comma- or space-separated).
    ///
    /// Systems: `ocentric` = planetocentric latitude (deg, of the point), east longitude (deg, 0–360),
    /// radius (m); `ographic` = planetographic (geodetic) latitude (deg), west longitude (deg, 0–360),
    /// height above the IAU ellipsoid 3396.19 × 3376.20 km (m); `xyz` = body-fixed Cartesian (m).
    /// Each good line gives one output line at full precision; a bad line is reported on stderr with
    /// its line number, and the exit status is non-zero at the end. Blank lines and lines starting with
    /// `#` are skipped.
    ///
    /// Example: echo "-14.5692 175.4729 3392500" | roverloc frames convert --from ocentric --to ographic
    Convert {
        /// Input system: ocentric, ographic or xyz.
        #[arg(long)]
        from: CoordSystem,
        /// Output system: ocentric, ographic or xyz.
        #[arg(long)]
        to: CoordSystem,
    },
    /// Print the rotation ICRF → Mars body-fixed at a UTC epoch as JSON (row-major, v_mbf = M v_icrf).
    ///
    /// Example: roverloc frames rotation --utc 2004-01-04T04:35:00
    Rotation {
        /// UTC epoch, ISO 8601 (calendar `2004-01-04T04:35:00` or ordinal `2004-004T04:35:00`; `Z` optional).
        #[arg(long)]
        utc: String,
        /// Rotation model: li2004 (the MER paper's IAU 2000 model, default) or iau2015 (with periodic terms).
        #[arg(long, default_value = "li2004")]
        model: String,
    },
    /// Convert body-fixed XYZ lines on stdin to a local frame at an origin (or back with --inverse).
    ///
    /// `s` = the MER S frame (north, east, down along the ellipsoid normal); `lsc` = east, north, up.
    ///
    /// Example: echo "3396200 10 20" | roverloc frames local --origin-xyz 3396190,0,0 --to lsc
    Local {
        /// Origin, body-fixed metres: X,Y,Z.
        #[arg(long, allow_hyphen_values = true, conflicts_with = "origin_ocentric")]
        origin_xyz: Option<String>,
        /// Origin, planetocentric: LAT_DEG,LON_EAST_DEG,RADIUS_M.
        #[arg(long, allow_hyphen_values = true)]
        origin_ocentric: Option<String>,
        /// Local frame: s or lsc.
        #[arg(long)]
        to: LocalKind,
        /// Read local coordinates and write body-fixed XYZ instead.
        #[arg(long)]
        inverse: bool,
    },
    /// Print the sun's geometry at a site and epoch as JSON (VSOP87 orbit with aberration, li2004 rotation; mean solar time from Mars24).
    ///
    /// Example: roverloc frames sun --utc 2004-01-04T04:35:00 --lat -14.5692 --lon 175.4729
    Sun {
        /// UTC epoch, ISO 8601.
        #[arg(long)]
        utc: String,
        /// Planetocentric latitude of the site, degrees.
        #[arg(long, allow_negative_numbers = true)]
        lat: f64,
        /// East longitude of the site, degrees.
        #[arg(long, allow_negative_numbers = true)]
        lon: f64,
        /// Radius of the site, metres (default: on the IAU ellipsoid).
        #[arg(long)]
        radius: Option<f64>,
    },
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Frames(cmd) => run_frames(cmd),
        Command::Camera(cmd) => run_camera(cmd),
        Command::Disparity { left, right, max_disparity, out, json, no_lsm } => {
            let s = roverloc::cli::disparity::run(&left, &right, max_disparity, &out, !no_lsm)?;
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                eprintln!(
                    "roverloc: {}×{} density {:.1} % in {:.3} s -> {}",
                    s.width,
                    s.height,
                    100.0 * s.density,
                    s.match_s,
                    s.out
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Import { files, out, name } => {
            let report = roverloc::cli::import::run(&files, &out, &name)?;
            for (file, e) in &report.failed {
                eprintln!("roverloc: not imported: {}: {e}", file.display());
            }
            eprintln!(
                "roverloc: imported {} product(s), {} stereo pair(s), {} file(s) not imported -> {}",
                report.imported.len(),
                report.pairs.len(),
                report.failed.len(),
                report.dataset.display()
            );
            Ok(if report.failed.is_empty() { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
        Command::Simulate { scenario, out, seed } => {
            let mut s = sim::Scenario::load(&scenario)?;
            if let Some(seed) = seed {
                s = s.with_seed(seed);
            }
            let bar = indicatif::ProgressBar::new(1);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg:>8} [{elapsed_precise}] {wide_bar} {pos}/{len} (eta {eta})",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            // Off a terminal (a log, CI) the bar is hidden: a line per stage and per tenth of it.
            let plain = bar.is_hidden();
            let started = std::time::Instant::now();
            let mut last: (&'static str, usize) = ("", usize::MAX);
            let summary = sim::simulate(&s, &out, &mut |p: sim::Progress| {
                bar.set_message(p.stage);
                bar.set_length(p.total as u64);
                bar.set_position(p.done as u64);
                let tenth = (p.done * 10).checked_div(p.total).unwrap_or(0);
                if plain && (p.stage != last.0 || tenth != last.1) {
                    last = (p.stage, tenth);
                    eprintln!(
                        "roverloc: simulate: {} {}/{} ({:.0} s)",
                        p.stage,
                        p.done,
                        p.total,
                        started.elapsed().as_secs_f64()
                    );
                }
            })?;
            bar.finish_and_clear();
            eprintln!(
                "roverloc: simulated {:?} (seed {}): {} images, {} sites, traverse {:.1} m in {:.1} s -> {}",
                s.name,
                s.seed,
                summary.images_per_camera.values().sum::<usize>(),
                summary.sites,
                summary.traverse_length_m,
                summary.timings_s.get("total_s").copied().unwrap_or_default(),
                out.display()
            );
            eprintln!(
                "  wheel contact: largest gap {:.1} mm, {:.2} % of samples above 1 cm; {} drive(s) halted by fault protection",
                1e3 * summary.wheel_contact_max_gap_m,
                100.0 * summary.wheel_contact_gap_over_1cm_fraction,
                summary.halted_drives
            );
            for h in &summary.halts {
                eprintln!(
                    "  halted: sol {} drive from site {} at (N {:.1}, E {:.1}) m: {}",
                    h.sol, h.site, h.north_east_m[0], h.north_east_m[1], h.reason
                );
            }
            for (stage, seconds) in &summary.timings_s {
                eprintln!("  {stage:>18}: {seconds:8.1} s");
            }
            for (camera, seconds) in &summary.render_s_per_image {
                eprintln!("  render {camera:>18}: {seconds:6.2} s per image");
            }
            for st in &summary.slip {
                eprintln!(
                    "  slip on {:>7}: {:7.1} m driven, mean {:5.1} %, max {:5.1} %",
                    st.soil,
                    st.distance_m,
                    100.0 * st.mean_slip,
                    100.0 * st.max_slip
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Radio { dataset, json } => {
            let (report, what) = roverloc::cli::radio::radio_fixes(&dataset)?;
            if json {
                print_json(&report)?;
            } else {
                write!(io::stdout().lock(), "{}", roverloc::cli::radio::radio_text(&report, &what))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bundle { bal, json, max_iterations, function_tolerance, linear } => {
            let linear_solver = match linear.as_str() {
                "auto" => bundle::LinearSolver::Auto,
                "dense" => bundle::LinearSolver::Dense,
                "sparse" => bundle::LinearSolver::Sparse,
                other => anyhow::bail!("--linear {other:?}: expected auto, dense or sparse"),
            };
            let config =
                bundle::SolverConfig { max_iterations, function_tolerance, linear_solver, ..Default::default() };
            let r = roverloc::cli::bundle::run_bal(&bal, &config)?;
            if json {
                let mut out = io::stdout().lock();
                serde_json::to_writer(&mut out, &r)?;
                writeln!(out)?;
            } else {
                eprintln!(
                    "roverloc: {}: {} cameras, {} points, {} observations; cost {:.9e} -> {:.9e} in {} iterations ({:?}), solve {:.3} s ({:?})",
                    r.file,
                    r.cameras,
                    r.points,
                    r.observations,
                    r.initial_cost,
                    r.final_cost,
                    r.iterations,
                    r.termination,
                    r.solve_seconds,
                    r.linear_solver
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Run { dataset, out, map_sites, vertical_parallax } => {
            let mut options = roverloc::pipeline::RunOptions { vertical_parallax, ..Default::default() };
            if let Some(MapSites(n)) = map_sites {
                options.map_sites = n;
            }
            let report = roverloc::pipeline::run_with(&dataset, &out, &options)?;
            let d = &report.dataset;
            eprintln!(
                "roverloc: {}: {} images, {} sites, {} drives, {} sols, traverse {:.1} m; report {}",
                d.name,
                d.images_per_camera.values().sum::<usize>(),
                d.sites,
                d.drives,
                d.sols,
                report.traverse_length_m,
                out.join("report.json").display()
            );
            for p in &d.left_out {
                eprintln!("roverloc: left out {} ({}): {}", p.file, p.what, p.message);
            }
            for s in report.stages.iter().filter(|s| s.status != "ran") {
                eprintln!("roverloc: stage {} {}: {}", s.name, s.status, s.reason);
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `--map-sites`: a number of sites, or every site (`None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct MapSites(Option<usize>);

fn parse_map_sites(s: &str) -> std::result::Result<MapSites, String> {
    match s.trim() {
        "all" => Ok(MapSites(None)),
        n => match n.parse::<usize>() {
            Ok(k) if k > 0 => Ok(MapSites(Some(k))),
            _ => Err(format!("{s:?} is neither a number of sites (1 or more) nor \"all\"")),
        },
    }
}

/// `--vertical-parallax`: `off`, `estimate` or `correct`.
fn parse_parallax_mode(s: &str) -> std::result::Result<mapping::stereo::ParallaxMode, String> {
    use mapping::stereo::ParallaxMode;
    match s.trim() {
        "off" => Ok(ParallaxMode::Off),
        "estimate" => Ok(ParallaxMode::Estimate),
        "correct" => Ok(ParallaxMode::Correct),
        _ => Err(format!("{s:?} is none of off, estimate, correct")),
    }
}

fn run_camera(cmd: CameraCommand) -> Result<ExitCode> {
    use roverloc::cli::camera as cam;
    let stdout = io::stdout();
    match cmd {
        CameraCommand::Info { file } => {
            print_json(&cam::info(&cam::load_camera(&file, dataset::import::Pixels::SizeOnly)?)?)
        }
        CameraCommand::Project { model } => {
            let m = cam::load_camera(&model, dataset::import::Pixels::SizeOnly)?.model;
            let summary =
                cam::filter_numbers::<3>(io::stdin().lock(), BufWriter::new(stdout.lock()), io::stderr(), |v| {
                    cam::project_line(&m, v)
                })?;
            Ok(exit_for(summary))
        }
        CameraCommand::Unproject { model } => {
            let m = cam::load_camera(&model, dataset::import::Pixels::SizeOnly)?.model;
            let summary =
                cam::filter_numbers::<2>(io::stdin().lock(), BufWriter::new(stdout.lock()), io::stderr(), |v| {
                    cam::unproject_line(&m, v)
                })?;
            Ok(exit_for(summary))
        }
        CameraCommand::Linearize { file, out } => print_json(&cam::linearize_file(&file, &out)?),
    }
}

fn run_frames(cmd: FramesCommand) -> Result<ExitCode> {
    let stdout = io::stdout();
    match cmd {
        FramesCommand::Convert { from, to } => {
            let summary = frames::filter_lines(io::stdin().lock(), BufWriter::new(stdout.lock()), io::stderr(), |v| {
                frames::convert_triple(from, to, v)
            })?;
            Ok(exit_for(summary))
        }
        FramesCommand::Rotation { utc, model } => {
            let model = mars_frames::rotation::RotationModel::by_name(&model)?;
            let report = frames::rotation_report(&utc, &model)?;
            print_json(&report)
        }
        FramesCommand::Local { origin_xyz, origin_ocentric, to, inverse } => {
            let frame = frames::local_frame(origin_xyz.as_deref(), origin_ocentric.as_deref())?;
            let summary = frames::filter_lines(io::stdin().lock(), BufWriter::new(stdout.lock()), io::stderr(), |v| {
                Ok(frames::local_triple(&frame, to, inverse, v))
            })?;
            Ok(exit_for(summary))
        }
        FramesCommand::Sun { utc, lat, lon, radius } => print_json(&frames::sun_report(&utc, lat, lon, radius)?),
    }
}

fn exit_for(summary: frames::FilterSummary) -> ExitCode {
    if summary.rejected > 0 {
        eprintln!("roverloc: {} line(s) rejected, {} converted", summary.rejected, summary.converted);
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn print_json(value: &impl serde::Serialize) -> Result<ExitCode> {
    let mut out = io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, value)?;
    writeln!(out)?;
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("roverloc: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
