//! `successrl plot …` and the figures (PNG and SVG) of every command: the shared drawing
//! helpers here (the embedded font, the palette, tick labels, writing both formats), one
//! module per kind of figure ([`line`](mod@line), [`heatmap`], [`bars`]) and per command
//! that draws its own ([`runs`], [`beta`], [`ablate`]).
//!
//! The font is embedded so that text renders the same on a bare CI machine as on a
//! laptop: nothing here reads system fonts.

pub mod ablate;
pub mod bars;
mod beta;
pub mod heatmap;
pub mod line;
mod runs;

use crate::error::CliResult;
use clap::Subcommand;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[derive(Subcommand)]
pub enum PlotCommand {
    /// The β-KL target's mean, variance and ν* over reward × next-state mean.
    BetaTargets(beta::BetaTargetsArgs),
    /// Learning curves of any runs, one line per config (mean ± sd over seeds), named
    /// by the config keys that differ between them.
    Runs(runs::RunsArgs),
}

pub fn run(cmd: &PlotCommand) -> CliResult {
    match cmd {
        PlotCommand::BetaTargets(args) => beta::run(args),
        PlotCommand::Runs(args) => runs::run(args),
    }
}

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`).
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// Registered as the generic family so SVG viewers fall back to a sans face too.
const FAMILY: &str = "sans-serif";
pub(crate) const TITLE: u32 = 40;
pub(crate) const LABEL: u32 = 30;
pub(crate) const TICK: u32 = 24;
/// Okabe–Ito, ordered so the low-contrast yellow comes last.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(0x00, 0x72, 0xB2),
    RGBColor(0xD5, 0x5E, 0x00),
    RGBColor(0x00, 0x9E, 0x73),
    RGBColor(0xE6, 0x9F, 0x00),
    RGBColor(0xCC, 0x79, 0xA7),
    RGBColor(0x56, 0xB4, 0xE9),
    RGBColor(0x00, 0x00, 0x00),
    RGBColor(0xF0, 0xE4, 0x42),
];

/// A figure that can be drawn on any backend, so PNG and SVG share one drawing routine.
pub(crate) trait Figure {
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

pub(crate) type DrawResult<DB> =
    Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

pub(crate) fn save(stem: &Path, figure: &impl Figure) -> Result<(), String> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let png = output(stem, "png");
    if !*FONT.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()) {
        return Err(format!("{}: the embedded font is invalid", png.display()));
    }
    let root = BitMapBackend::new(&png, figure.size()).into_drawing_area();
    (figure.draw(&root).and_then(|()| root.present()))
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let svg = output(stem, "svg");
    let root = SVGBackend::new(&svg, figure.size()).into_drawing_area();
    (figure.draw(&root).and_then(|()| root.present()))
        .map_err(|e| format!("{}: {e}", svg.display()))
}

/// `<stem>.<ext>`, keeping any dots already in the stem (e.g. `lr0.1`).
pub(crate) fn output(stem: &Path, ext: &str) -> PathBuf {
    let mut name = stem.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    name.into()
}

pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().into()
}

fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (lo <= hi).then_some((lo, hi))
}

/// Widens `[lo, hi]` by 5%, or around a constant so that the range is never empty.
pub(crate) fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.05 * lo.abs().max(1.0)
    };
    (lo - pad, hi + pad)
}

/// A tick label with just enough digits for ticks `step` apart, scientific for
/// very large or small magnitudes (so 1e-6 never prints as "0.00000").
fn tick(v: f64, step: f64) -> String {
    let step_exp = step.log10().floor();
    let decimals = (-step_exp).max(0.0) as usize;
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    if step_exp >= -3.0 && v.abs() < 1e5 {
        format!("{v:.decimals$}")
    } else if v == 0.0 {
        "0".into()
    } else {
        let digits = (v.abs().log10().floor() - step_exp).max(0.0) as usize;
        format!("{v:.digits$e}")
    }
}

/// Formats the ticks of a linear axis over `(lo, hi)` with at most `n` ticks, which
/// plotters spaces by the smallest step of 1, 2 or 5 × 10^k that fits.
pub(crate) fn linear_ticks((lo, hi): (f64, f64), n: usize) -> impl Fn(&f64) -> String {
    let (span, n) = (hi - lo, n as f64);
    let base = 10f64.powf((span / n).log10().floor());
    let fits = |&step: &f64| span / step < n;
    let step = [1.0, 2.0, 5.0].map(|m| m * base).into_iter().find(fits);
    move |v| tick(*v, step.unwrap_or(10.0 * base))
}

/// Width and height from a PNG's IHDR chunk (for the figures' tests).
#[cfg(test)]
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    (be(16), be(20))
}
