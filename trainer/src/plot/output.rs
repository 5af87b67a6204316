//! Output: a drawing rendered into an RGB buffer, encoded as PNG in memory and written with
//! [`crate::atomic::write_atomic`].

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::error::PlotError;
use super::text::ensure_font;
use crate::atomic::write_atomic;

/// The drawing area the plots draw on.
pub(super) type Root<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Renders with `draw` into a `size` RGB picture, encodes it as PNG and writes it to `path`
/// atomically (nothing is written when drawing or encoding fails).
pub(super) fn write_png_atomically(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Root<'_>) -> Result<(), String>,
) -> Result<(), PlotError> {
    ensure_font()?;
    if path.file_name().is_none() {
        return Err(PlotError::InvalidInput(format!(
            "{} is not a file path",
            path.display()
        )));
    }
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let mut png = Vec::new();
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        let r = draw(&root).and_then(|()| root.present().map_err(|e| e.to_string()));
        drop(root); // the backend is gone before its buffer is read below
        r
    }
    .and_then(|()| encode_png(&mut png, size, &pixels).map_err(|e| format!("PNG encoding: {e}")))
    .map_err(|message| PlotError::Backend {
        path: path.to_path_buf(),
        message,
    })?;
    write_atomic(path, &png).map_err(|e| PlotError::Io {
        path: e.path,
        source: e.source,
    })
}

/// Encodes RGB pixels as a PNG: indexed colour where the picture has at most 256 colours (curves),
/// else RGB; best compression with adaptive filtering either way (heatmaps are several times smaller
/// than plotters' own encoding).
fn encode_png(out: &mut Vec<u8>, size: (u32, u32), rgb: &[u8]) -> Result<(), png::EncodingError> {
    let mut palette: Vec<[u8; 3]> = Vec::new();
    let mut index = std::collections::HashMap::new();
    let mut indexed = Vec::with_capacity(rgb.len() / 3);
    for px in rgb.chunks_exact(3) {
        let c = [px[0], px[1], px[2]];
        let next = palette.len();
        let i = *index.entry(c).or_insert(next);
        if i == next {
            if next == 256 {
                break;
            }
            palette.push(c);
        }
        indexed.push(i as u8);
    }
    let mut encoder = png::Encoder::new(out, size.0, size.1);
    encoder.set_compression(png::Compression::Best);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let fits = indexed.len() * 3 == rgb.len();
    if fits {
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_palette(palette.concat());
    } else {
        encoder.set_color(png::ColorType::Rgb);
    }
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    if fits {
        writer.write_image_data(&indexed)?;
    } else {
        // Smooth gradients (heatmaps): 5 bits per channel, invisible on a colour scale but half the
        // bytes after compression.
        let posterised: Vec<u8> = rgb.iter().map(|&v| (v & 0xF8) | (v >> 5)).collect();
        writer.write_image_data(&posterised)?;
    }
    writer.finish()
}
