//! The `polyknee plot` command: arguments, reading the rows, the figure.

use std::path::{Path, PathBuf};

use polyknee_common::profile::Profile;

use super::{
    DEFAULT_HEIGHT_PX, DEFAULT_WIDTH_PX, PlotData, csv, motor_limit_rpm, render_png, titles,
};
use crate::record::Row;

/// Loads a profile as the other commands do: `path`, else `profiles/sim.toml` when it exists
/// in the working directory, else the built-in default; then the `--set` overrides.
pub(crate) fn load_profile(path: Option<&Path>, sets: &[String]) -> Result<Profile, String> {
    let local = PathBuf::from("profiles/sim.toml");
    let path = path
        .map(Path::to_path_buf)
        .or_else(|| local.is_file().then_some(local));
    Profile::load(path.as_deref(), sets).map_err(|e| e.to_string())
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

/// Reads rows from a file that is not CSV (e.g. an MCAP recording).
pub type RowReader<'a> = &'a dyn Fn(&Path) -> Result<Vec<Row>, String>;

/// Runs `polyknee plot`: reads the rows (CSV here, anything else through `read_other`), draws
/// them and returns the PNG's path.
pub fn plot_main(args: &PlotArgs, read_other: Option<RowReader>) -> Result<PathBuf, String> {
    let is_csv = args
        .input
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let rows = match (is_csv, read_other) {
        (true, _) => csv::read_rows(&args.input)?,
        (false, Some(read)) => read(&args.input)?,
        (false, None) => {
            return Err(format!(
                "plot: {}: not a .csv; give a file written by `polyknee run --csv FILE`",
                args.input.display()
            ));
        }
    };
    let profile = load_profile(args.profile.as_deref(), &args.set)?;
    let (title, subtitle) = titles(&profile, &rows);
    let title = args.title.clone().unwrap_or(title);
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.input.with_extension("png"));
    let data = PlotData::from_rows(title, subtitle, &rows, motor_limit_rpm(&profile));
    render_png(&data, &out, args.width, args.height).map_err(|e| e.to_string())?;
    Ok(out)
}
