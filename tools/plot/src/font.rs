//! The TTF the figures are drawn with. plotters' `ab_glyph` backend has no system font lookup
//! (no fontconfig at build time), so a font file is found and registered once, at run time:
//! `POLYKNEE_FONT`, then the usual places of DejaVu Sans, Liberation Sans and Noto Sans.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use plotters::style::FontStyle;

use super::PlotError;

/// Environment variable naming the TTF/OTF file to draw text with.
pub const FONT_ENV: &str = "POLYKNEE_FONT";

/// Family name the font is registered under and every text style uses.
pub const FAMILY: &str = "sans-serif";

/// Where a sans-serif TTF usually lives (Debian/Ubuntu, Arch, Fedora, macOS).
const CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Why no font could be registered (each message names the fix).
#[derive(Debug, Clone, thiserror::Error)]
pub enum FontError {
    /// [`FONT_ENV`] names something that is not a file.
    #[error(
        "{FONT_ENV}={} is not a file; point it at a .ttf (e.g. {}) or unset it",
        path.display(),
        CANDIDATES[0]
    )]
    EnvNotAFile {
        /// The value of [`FONT_ENV`].
        path: PathBuf,
    },
    /// None of the usual places holds a font.
    #[error(
        "no TrueType font found (tried {tried}); install one (`apt-get install fonts-dejavu-core`) or set {FONT_ENV}=/path/to/font.ttf"
    )]
    NotFound {
        /// The places tried, comma-separated.
        tried: String,
    },
    /// The font file cannot be read.
    #[error("cannot read font {}: {source}; set {FONT_ENV} to a readable .ttf", path.display())]
    Read {
        /// The font file.
        path: PathBuf,
        /// Why (shared: the first outcome is kept for the process).
        source: Arc<std::io::Error>,
    },
    /// The file is not a font plotters can load.
    #[error("{} is not a TrueType/OpenType font; set {FONT_ENV} to a .ttf file", path.display())]
    NotAFont {
        /// The file.
        path: PathBuf,
    },
}

/// The font file: `env` (the value of [`FONT_ENV`]) when given, else the first of `candidates`
/// that exists.
fn find_font(env: Option<PathBuf>, candidates: &[&str]) -> Result<PathBuf, FontError> {
    if let Some(p) = env {
        return if p.is_file() {
            Ok(p)
        } else {
            Err(FontError::EnvNotAFile { path: p })
        };
    }
    candidates
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
        .ok_or_else(|| FontError::NotFound {
            tried: candidates.join(", "),
        })
}

/// The outcome of the first registration: the font file, or why there is none.
static REGISTERED: OnceLock<Result<PathBuf, FontError>> = OnceLock::new();

/// Finds and registers the font once per process; later calls return the first outcome.
pub(crate) fn ensure_font() -> Result<(), PlotError> {
    REGISTERED
        .get_or_init(|| {
            let env = std::env::var_os(FONT_ENV)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from);
            let path = find_font(env, CANDIDATES)?;
            let bytes = std::fs::read(&path).map_err(|e| FontError::Read {
                path: path.clone(),
                source: Arc::new(e),
            })?;
            // plotters keeps `&'static` font data: the file is read once and kept for the process
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font(FAMILY, FontStyle::Normal, bytes)
                .map_err(|_| FontError::NotAFont { path: path.clone() })?;
            Ok(path)
        })
        .as_ref()
        .map(|_| ())
        .map_err(|e| PlotError::Font(e.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_fonts_name_the_fix() {
        let err = find_font(None, &["/nonexistent/a.ttf", "/nonexistent/b.ttf"])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("fonts-dejavu-core"), "{err}");
        assert!(err.contains(FONT_ENV), "{err}");
        assert!(err.contains("/nonexistent/b.ttf"), "{err}");
    }

    #[test]
    fn env_path_wins_and_is_checked() {
        let err = find_font(Some(PathBuf::from("/nonexistent/x.ttf")), CANDIDATES)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("POLYKNEE_FONT=/nonexistent/x.ttf"), "{err}");
        let this_file = PathBuf::from(file!());
        if this_file.is_file() {
            assert_eq!(
                find_font(Some(this_file.clone()), &[]).ok(),
                Some(this_file)
            );
        }
    }
}
