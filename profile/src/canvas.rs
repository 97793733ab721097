//! Drawing a figure to a file, shared by the profiler's plots and the evaluation's: SVG or
//! PNG by the file's extension, text in an embedded DejaVu Sans (the `dejavu` crate, so no
//! system font is needed), PNGs encoded with the `png` crate from plotters' RGB buffer, and
//! the file written whole or not at all.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Okabe & Ito's colour-blind-safe palette, yellow and black left out: one colour per line
/// of a figure.
pub const OKABE_ITO: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
];

/// The family the embedded font is registered as, and every text style uses.
pub const FONT: &str = "sans-serif";

/// Why a figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum CanvasError {
    /// The file name ends neither in `.svg` nor in `.png`.
    #[error("cannot plot to {}: the file name must end in .svg or .png", path.display())]
    UnsupportedExtension {
        /// The path asked for.
        path: PathBuf,
    },
    /// The embedded font did not load (a broken build).
    #[error("the plot's embedded font could not be loaded")]
    Font,
    /// Plotters failed to draw.
    #[error("drawing the plot failed: {0}")]
    Draw(String),
    /// The PNG encoder failed.
    #[error("encoding the PNG failed: {0}")]
    Encode(#[from] png::EncodingError),
    /// Writing the file failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file being written.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// A plotters drawing error as a [`CanvasError::Draw`].
pub fn draw_error<E: std::error::Error + Send + Sync>(error: DrawingAreaErrorKind<E>) -> CanvasError {
    CanvasError::Draw(error.to_string())
}

/// Registers DejaVu Sans, regular and bold, as [`FONT`], once per process.
pub fn register_fonts() -> Result<(), CanvasError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok { Ok(()) } else { Err(CanvasError::Font) }
}

/// Something drawn at a fixed size onto any plotters backend.
pub trait Figure {
    /// The figure's own error, which a [`CanvasError`] converts into.
    type Error: From<CanvasError>;
    /// Width and height, pixels.
    fn size(&self) -> (u32, u32);
    /// Draws onto `root`, which is [`Figure::size`] big.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), Self::Error>
    where
        DB::ErrorType: 'static;
}

enum Format {
    Svg,
    Png,
}

impl Format {
    fn of(path: &Path) -> Result<Format, CanvasError> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg") => Ok(Format::Svg),
            Some("png") => Ok(Format::Png),
            _ => Err(CanvasError::UnsupportedExtension {
                path: path.to_path_buf(),
            }),
        }
    }
}

/// Checks that `path` names a file [`render`] can write (it ends in `.svg` or `.png`, in any
/// case): for a command to refuse a plot path before doing the work the plot is of.
pub fn check_path(path: &Path) -> Result<(), CanvasError> {
    Format::of(path).map(|_| ())
}

/// Draws `figure` to `path`, SVG or PNG by its extension, whole or not at all (a temporary
/// file renamed into place).
pub fn render<F: Figure>(figure: &F, path: &Path) -> Result<(), F::Error> {
    let format = Format::of(path)?;
    register_fonts()?;
    let size = figure.size();
    match format {
        Format::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                figure.draw(&root)?;
                root.present().map_err(draw_error)?;
            }
            Ok(write_file(path, svg.as_bytes())?)
        }
        Format::Png => {
            let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
                figure.draw(&root)?;
                root.present().map_err(draw_error)?;
            }
            Ok(write_file(path, &encode_png(size, &pixels)?)?)
        }
    }
}

fn encode_png(size: (u32, u32), pixels: &[u8]) -> Result<Vec<u8>, CanvasError> {
    let mut encoded = Vec::new();
    let mut encoder = png::Encoder::new(&mut encoded, size.0, size.1);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(pixels)?;
    writer.finish()?;
    Ok(encoded)
}

/// Writes `bytes` to a sibling temporary file, then renames it to `path`.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), CanvasError> {
    let write_error = |source| CanvasError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut temporary = path.as_os_str().to_owned();
    temporary.push(".tmp");
    let temporary = PathBuf::from(temporary);
    std::fs::write(&temporary, bytes).map_err(write_error)?;
    std::fs::rename(&temporary, path).map_err(|e| {
        let _ = std::fs::remove_file(&temporary);
        write_error(e)
    })
}
