//! The `polyknee plot` command: arguments, reading the rows, the figure.

use std::path::{Path, PathBuf};

use polyknee_common::profile::Profile;

use polyknee_common::profile::ProfileError;
use polyknee_runlog::Row;

use super::{
    DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX, PlotData, PlotError, csv, motor_limit_rpm, render_png,
    titles,
};

/// Loads a profile as the other commands do: `path`, else `profiles/sim.toml` when it exists
/// in the working directory, else the built-in default; then the `--set` overrides.
pub fn load_profile(path: Option<&Path>, sets: &[String]) -> Result<Profile, ProfileError> {
    let local = PathBuf::from("profiles/sim.toml");
    let path = path
        .map(Path::to_path_buf)
        .or_else(|| local.is_file().then_some(local));
    Profile::load(path.as_deref(), sets)
}

/// `polyknee plot`: draw a recorded run as a PNG.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PlotArgs {
    /// The run: a CSV written by `polyknee run --csv FILE` (or a recording, when the command
    /// has a reader for it).
    pub input: PathBuf,
    /// Output PNG; default: the input with the extension .png.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Width, px.
    #[arg(long, default_value_t = DEFAULT_WIDTH_PX)]
    pub width: u32,
    /// Height, px.
    #[arg(long, default_value_t = DEFAULT_HEIGHT_PX)]
    pub height: u32,
    /// Title; default: the profile and controller.
    #[arg(long)]
    pub title: Option<String>,
    /// Profile of the run (title, speed limit); default: profiles/sim.toml.
    #[arg(long)]
    pub profile: Option<PathBuf>,
    /// Override a profile value, e.g. --set controller.kind=pid (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Reads rows from a file that is not CSV (e.g. an MCAP recording); its error is shown as is.
pub type RowReader<'a> =
    &'a dyn Fn(&Path) -> Result<Vec<Row>, Box<dyn std::error::Error + Send + Sync>>;

/// Runs `polyknee plot`: reads the rows (CSV here, anything else through `read_other`), draws
/// them and returns the PNG's path.
pub fn plot_main(args: &PlotArgs, read_other: Option<RowReader>) -> Result<PathBuf, PlotError> {
    let is_csv = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let rows = match (is_csv, read_other) {
        (true, _) => csv::read_rows(&args.input)?,
        (false, Some(read)) => read(&args.input).map_err(PlotError::Reader)?,
        (false, None) => return Err(PlotError::NotCsv(args.input.clone())),
    };
    let profile = load_profile(args.profile.as_deref(), &args.set)?;
    let (title, subtitle) = titles(&profile, &rows);
    let title = args.title.clone().unwrap_or(title);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.input.with_extension("png"));
    let data = PlotData::from_rows(title, subtitle, &rows, motor_limit_rpm(&profile));
    render_png(&data, &out, args.width, args.height)?;
    Ok(out)
}
