//! The `.pucl` byte layout: header, postcard body, CRC-32; limits, [`ModelError`], [`ModelKind`] and the
//! wire types of the body ([`Activation`]).
//!
//! ```text
//! offset  size  field
//! 0       4     magic  b"PUCL"
//! 4       2     format version, u16 little-endian (= FORMAT_VERSION)
//! 6       4     body length N, u32 little-endian
//! 10      N     body (postcard; see FORMAT.md)
//! 10+N    4     CRC-32 (IEEE 802.3, reflected, init and final xor 0xFFFF_FFFF) of bytes 0 .. 10+N, LE
//! ```
//!
//! The full specification, field by field, is `core/FORMAT.md`.

use core::fmt;

use serde::{Deserialize, Serialize};

/// The four magic bytes that open every `.pucl` file.
pub const MAGIC: [u8; 4] = *b"PUCL";
/// The format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 5;
/// Bytes before the body: magic, version, body length.
pub const HEADER_LEN: usize = 10;
/// Bytes after the body: the CRC-32.
pub const TRAILER_LEN: usize = 4;

/// Every layer's `weights` and `channels` byte strings start at a file offset that is a multiple of
/// this (format v5: a `pad` byte string of `0 .. ALIGN` zero bytes precedes each), so that a file held
/// at a 4-aligned address can be read a word at a time in place.
pub const ALIGN: usize = 4;

/// A model file held at an [`ALIGN`]-aligned address, e.g.
/// `static MODEL: &Aligned<[u8]> = &Aligned(*include_bytes!("model.pucl"));` then
/// `ConstraintModel::from_bytes(&MODEL.0)`: the fixed kernel of the point robots' shape then reads the
/// file's weight sections as words in place (`ConstraintModel::reads_words_in_place`).
/// `include_bytes!` alone promises no alignment.
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(pub T);

const _: () = assert!(core::mem::align_of::<Aligned<[u8; 0]>>() == ALIGN);

/// Maximum number of layers (hidden layers plus the output layer).
pub const MAX_LAYERS: usize = 8;
/// Maximum number of neurons in any layer, and maximum fan-in of any neuron.
///
/// int8 models additionally need `⌈in_dim⌉₄ + ⌈out_dim⌉₄ ≤` [`MAX_SCRATCH`] for hidden layers.
pub const MAX_WIDTH: usize = 64;
/// Maximum number of state entries the network reads (the width of its input layer).
pub const MAX_INPUTS: usize = MAX_WIDTH;
/// Maximum dimension of the state vector (input indices are stored as one byte each).
pub const MAX_STATE_DIM: usize = 255;
/// Maximum length in bytes of the environment name and of each state name.
pub const MAX_NAME_LEN: usize = 64;
/// Maximum number of ensemble members a verdict record may name (`VerdictInfo::members`).
pub const MAX_MEMBERS: u16 = 1024;
/// int8 models: quantised activations (network inputs included) lie in `ACT_MIN ..= ACT_MAX`
/// (11-bit signed, stored as `i16`).
pub const ACT_MIN: i32 = -1024;
/// See [`ACT_MIN`].
pub const ACT_MAX: i32 = 1023;
/// int8 models: every accumulator (bias plus dot product, for any inputs in `ACT_MIN ..= ACT_MAX`)
/// lies in `-LANE_LIMIT .. LANE_LIMIT` (`2^23`); the loader checks `|b| + 1024·Σ|w| < 2^23` per channel.
/// Two channels then share one 64-bit accumulator exactly (the weight word is `w₀ + w₁·2^24`).
pub const LANE_LIMIT: i32 = 1 << 23;
/// int8 models: the `shift` byte every hidden layer stores: its multipliers are in units of
/// `2^-HIDDEN_SHIFT` (activation `= round(acc · m · 2^-32)`, see `FORMAT.md`).
pub const HIDDEN_SHIFT: u8 = 32;
/// int8 models: number of `i16` activation slots of the evaluation scratch. A hidden layer's input and
/// output vectors, each rounded up to a multiple of [`INT8_GROUP`], occupy disjoint slots:
/// `⌈in_dim⌉₄ + ⌈out_dim⌉₄ ≤ MAX_SCRATCH` for every hidden layer.
pub const MAX_SCRATCH: usize = 64;

/// int8 hidden layers process their channels in groups of this many (padded with empty channels).
pub const INT8_GROUP: usize = 4;
/// Bytes per group record of an int8 hidden layer: two initial 64-bit pair accumulators (the biases)
/// and four fixed-point multipliers.
pub const INT8_GROUP_LEN: usize = 32;
/// Bytes of the record of the int8 output layer: its bias, i32.
pub const INT8_OUTPUT_LEN: usize = 4;
/// Bytes per output channel record of an f32 layer: bias f32.
pub const F32_CHANNEL_LEN: usize = 4;

/// Why a byte string is not a loadable model (or why a model could not be encoded).
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModelError {
    /// The bytes do not start with [`MAGIC`].
    BadMagic,
    /// The format version is not [`FORMAT_VERSION`].
    UnsupportedVersion,
    /// The CRC-32 stored at the end does not match the bytes.
    ChecksumMismatch,
    /// The bytes end before the length the header announces.
    Truncated,
    /// There are bytes after the CRC-32.
    TrailingBytes,
    /// The body does not decode, or its fields are inconsistent (layer chaining, lengths, scales, ...).
    Malformed,
    /// A dimension exceeds [`MAX_LAYERS`], [`MAX_WIDTH`], [`MAX_INPUTS`], [`MAX_STATE_DIM`] or a similar limit.
    LimitsExceeded,
    /// The output buffer is too small for the encoded model.
    BufferTooSmall,
    /// The float model handed to the encoder is inconsistent (dimensions, non-finite values, threshold).
    InvalidSpec,
    /// The calibration states handed to the int8 encoder are empty, of the wrong length or not finite.
    InvalidCalibration,
    /// A signed model was required but the file has no signature trailer.
    Unsigned,
    /// The signature trailer is malformed, the public key is invalid, or the Ed25519 signature does not
    /// verify (the file was altered or signed with another key).
    BadSignature,
    /// The signature verifies but the file's rollback counter is below the minimum the caller accepts.
    RolledBack,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ModelError::BadMagic => "not a .pucl model (bad magic bytes)",
            ModelError::UnsupportedVersion => "unsupported .pucl format version",
            ModelError::ChecksumMismatch => "CRC-32 checksum mismatch (corrupted model)",
            ModelError::Truncated => "model bytes are truncated",
            ModelError::TrailingBytes => "unexpected bytes after the model",
            ModelError::Malformed => "malformed model body",
            ModelError::LimitsExceeded => {
                "model exceeds the supported limits (layers, width, inputs)"
            }
            ModelError::BufferTooSmall => "output buffer too small for the encoded model",
            ModelError::InvalidSpec => "invalid float model specification",
            ModelError::InvalidCalibration => "invalid or empty calibration states",
            ModelError::Unsigned => "the model is not signed",
            ModelError::BadSignature => {
                "signature check failed (tampered file, wrong key or malformed signature)"
            }
            ModelError::RolledBack => "the model's rollback counter is below the accepted minimum",
        })
    }
}

impl core::error::Error for ModelError {}

/// Which arithmetic a model uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ModelKind {
    /// int8 weights, int32 biases, fixed-point requantisation; integer-only from the quantised input on.
    Int8,
    /// f32 weights and biases (reference model, FPU boards).
    F32,
}

impl ModelKind {
    /// The byte that encodes this kind in the body.
    pub const fn tag(self) -> u8 {
        match self {
            ModelKind::Int8 => 0,
            ModelKind::F32 => 1,
        }
    }

    /// The kind encoded by `tag`, if any.
    pub const fn from_tag(tag: u8) -> Option<Self> {
        match tag {
            0 => Some(ModelKind::Int8),
            1 => Some(ModelKind::F32),
            _ => None,
        }
    }

    /// Bytes of the weights of a layer of this kind with `in_dim` inputs and `out_dim` outputs (`last`:
    /// the output layer).
    pub const fn weights_len(self, in_dim: usize, out_dim: usize, last: bool) -> usize {
        match (self, last) {
            (ModelKind::Int8, false) => {
                out_dim.div_ceil(INT8_GROUP) * in_dim.next_multiple_of(2) * 8
            }
            (ModelKind::Int8, true) => out_dim * in_dim,
            (ModelKind::F32, _) => out_dim * in_dim * 4,
        }
    }

    /// Bytes of the per-channel records of a layer of this kind with `out_dim` outputs.
    pub const fn channels_len(self, out_dim: usize, last: bool) -> usize {
        match (self, last) {
            (ModelKind::Int8, false) => out_dim.div_ceil(INT8_GROUP) * INT8_GROUP_LEN,
            (ModelKind::Int8, true) => out_dim * INT8_OUTPUT_LEN,
            (ModelKind::F32, _) => out_dim * F32_CHANNEL_LEN,
        }
    }
}

/// The activation that follows a layer (stored in the body as a postcard enum, see `FORMAT.md`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    /// `y = x` (required for the output layer).
    Identity,
    /// `y = x` for `x ≥ 0`, `y = slope · x` otherwise; `0 ≤ slope ≤ 1` (`slope = 0` is ReLU).
    LeakyRelu {
        /// The slope for negative inputs.
        slope: f32,
    },
}

impl Activation {
    /// The slope applied to negative inputs (1 for [`Activation::Identity`]).
    pub fn negative_slope(self) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::LeakyRelu { slope } => slope,
        }
    }

    /// Applies the activation to `x`.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        leaky(x, self.negative_slope())
    }
}

/// `z` for `z ≥ 0`, else `z · slope` (NaN stays NaN). Both sides are computed, then selected: a
/// branch on the sign would mispredict on about half of a layer's channels.
#[inline(always)]
pub(crate) fn leaky(z: f32, slope: f32) -> f32 {
    let negative = z * slope;
    if z >= 0.0 {
        z
    } else {
        negative
    }
}

/// `n` rounded up to a multiple of [`INT8_GROUP`]: the scratch slots an int8 vector of `n` activations
/// occupies (int8 layers write their outputs a group at a time).
pub(crate) const fn round_up_to_group(n: usize) -> usize {
    n.next_multiple_of(INT8_GROUP)
}

/// Whether `x` is admissible for a stored fraction (IoU, agreement, verdict figures): NaN (unknown) or
/// in `[0, 1]`.
pub(crate) fn is_ratio(x: f32) -> bool {
    x.is_nan() || (0.0..=1.0).contains(&x)
}

/// The little-endian f32 at byte `at` of `b` (0 when `b` is too short; callers pass validated slices).
#[inline]
pub(crate) fn f32_at(b: &[u8], at: usize) -> f32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => f32::from_le_bytes([a, b, c, d]),
        _ => 0.0,
    }
}

/// The little-endian i32 at byte `at` of `b` (0 when `b` is too short; callers pass validated slices).
#[inline]
pub(crate) fn i32_at(b: &[u8], at: usize) -> i32 {
    match b.get(at..at + 4) {
        Some(&[a, b, c, d]) => i32::from_le_bytes([a, b, c, d]),
        _ => 0,
    }
}

const fn crc_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static CRC_TABLE: [u32; 256] = crc_table();

/// CRC-32 (IEEE 802.3: reflected polynomial `0xEDB88320`, init and final xor `0xFFFF_FFFF`) of `bytes`.
///
/// `crc32(b"123456789") == 0xCBF4_3926`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c = CRC_TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// Checks the header, length and CRC of a `.pucl` file and returns its body.
///
/// The checks run in the order magic, version, length, CRC, so that the error names the first problem.
pub(crate) fn split_frame(bytes: &[u8]) -> Result<&[u8], ModelError> {
    let magic_len = bytes.len().min(MAGIC.len());
    if bytes[..magic_len] != MAGIC[..magic_len] {
        return Err(ModelError::BadMagic);
    }
    let Some((header, rest)) = bytes.split_first_chunk::<HEADER_LEN>() else {
        return Err(ModelError::Truncated);
    };
    if u16::from_le_bytes([header[4], header[5]]) != FORMAT_VERSION {
        return Err(ModelError::UnsupportedVersion);
    }
    let body_len = u32::from_le_bytes([header[6], header[7], header[8], header[9]]) as usize;
    let Some(needed) = body_len.checked_add(TRAILER_LEN) else {
        return Err(ModelError::Truncated);
    };
    if rest.len() < needed {
        return Err(ModelError::Truncated);
    }
    if rest.len() > needed {
        return Err(ModelError::TrailingBytes);
    }
    let (covered, crc) = bytes.split_at(HEADER_LEN + body_len);
    let stored = match crc {
        [a, b, c, d] => u32::from_le_bytes([*a, *b, *c, *d]),
        _ => return Err(ModelError::Truncated),
    };
    if crc32(covered) != stored {
        return Err(ModelError::ChecksumMismatch);
    }
    Ok(&covered[HEADER_LEN..])
}

/// Wraps a body that was written at `out[HEADER_LEN .. HEADER_LEN + body_len]` with the header and CRC.
/// Returns the total file length.
pub(crate) fn finish_frame(out: &mut [u8], body_len: usize) -> Result<usize, ModelError> {
    let total = HEADER_LEN + body_len + TRAILER_LEN;
    if out.len() < total {
        return Err(ModelError::BufferTooSmall);
    }
    let len32 = u32::try_from(body_len).map_err(|_| ModelError::LimitsExceeded)?;
    out[..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[6..10].copy_from_slice(&len32.to_le_bytes());
    let crc = crc32(&out[..HEADER_LEN + body_len]);
    out[HEADER_LEN + body_len..total].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Sequential postcard reader over a body: each field is one postcard value.
#[derive(Clone)]
pub(crate) struct Reader<'a> {
    rest: &'a [u8],
    /// The file offset just past the last byte (for [`Reader::aligned_bytes_exact`]).
    end: usize,
}

impl<'a> Reader<'a> {
    /// A reader of `bytes`, which start at file offset `start`.
    pub(crate) fn new(bytes: &'a [u8], start: usize) -> Self {
        Reader {
            rest: bytes,
            end: start.saturating_add(bytes.len()),
        }
    }

    /// Takes one postcard value.
    pub(crate) fn take<T: serde::Deserialize<'a>>(&mut self) -> Result<T, ModelError> {
        let (v, rest) =
            postcard::take_from_bytes::<T>(self.rest).map_err(|_| ModelError::Malformed)?;
        self.rest = rest;
        Ok(v)
    }

    /// Takes a postcard byte string (varint length + raw bytes), borrowed in place.
    pub(crate) fn bytes(&mut self) -> Result<&'a [u8], ModelError> {
        self.take::<&'a [u8]>()
    }

    /// Takes a postcard byte string that must be exactly `len` bytes long.
    pub(crate) fn bytes_exact(&mut self, len: usize) -> Result<&'a [u8], ModelError> {
        let b = self.bytes()?;
        if b.len() == len {
            Ok(b)
        } else {
            Err(ModelError::Malformed)
        }
    }

    /// Takes a layer's aligned byte string (format v5), which must be exactly `len` bytes long: a `pad`
    /// byte string of fewer than [`ALIGN`] zero bytes, then the byte string, whose first byte must lie
    /// at a file offset that is a multiple of [`ALIGN`] (exactly one pad length achieves that).
    pub(crate) fn aligned_bytes_exact(&mut self, len: usize) -> Result<&'a [u8], ModelError> {
        let pad = self.bytes()?;
        if pad.len() >= ALIGN || pad.iter().any(|&b| b != 0) {
            return Err(ModelError::Malformed);
        }
        let b = self.bytes_exact(len)?;
        // The content ends where the rest begins.
        let at = self.end.saturating_sub(self.rest.len()).saturating_sub(len);
        if at.is_multiple_of(ALIGN) {
            Ok(b)
        } else {
            Err(ModelError::Malformed)
        }
    }

    /// Takes a varint length and checks it against `1..=max` (`LimitsExceeded` above `max`).
    pub(crate) fn count(&mut self, max: usize) -> Result<usize, ModelError> {
        let n = self.take::<u32>()? as usize;
        if n == 0 {
            Err(ModelError::Malformed)
        } else if n > max {
            Err(ModelError::LimitsExceeded)
        } else {
            Ok(n)
        }
    }

    /// The bytes not yet read.
    pub(crate) fn rest(&self) -> &'a [u8] {
        self.rest
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.rest.is_empty()
    }
}

/// Sequential postcard writer into a caller buffer.
pub(crate) struct Writer<'o> {
    out: &'o mut [u8],
    pos: usize,
}

impl<'o> Writer<'o> {
    /// A writer that starts at `start` of `out`.
    pub(crate) fn new(out: &'o mut [u8], start: usize) -> Self {
        Writer { out, pos: start }
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    /// Writes one postcard value.
    pub(crate) fn put<T: serde::Serialize + ?Sized>(&mut self, v: &T) -> Result<(), ModelError> {
        let tail = self
            .out
            .get_mut(self.pos..)
            .ok_or(ModelError::BufferTooSmall)?;
        let used = postcard::to_slice(v, tail)
            .map_err(|_| ModelError::BufferTooSmall)?
            .len();
        self.pos += used;
        Ok(())
    }

    /// Writes a postcard byte string of `len` bytes produced by `fill` (which receives the raw region).
    pub(crate) fn put_bytes_with(
        &mut self,
        len: usize,
        fill: impl FnOnce(&mut [u8]) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        let len32 = u32::try_from(len).map_err(|_| ModelError::LimitsExceeded)?;
        self.put(&len32)?;
        let region = self
            .out
            .get_mut(self.pos..self.pos + len)
            .ok_or(ModelError::BufferTooSmall)?;
        fill(region)?;
        self.pos += len;
        Ok(())
    }

    /// Writes a layer's aligned byte string (format v5): the `pad` byte string of zeros that puts the
    /// first byte of the following byte string of `len` bytes at a multiple of [`ALIGN`], then that
    /// byte string (see [`Writer::put_bytes_with`]).
    pub(crate) fn put_aligned_bytes_with(
        &mut self,
        len: usize,
        fill: impl FnOnce(&mut [u8]) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        // The pad's own length varint is one byte; the content starts after it, the pad and the
        // content's length varint.
        // LEB128: one byte per 7 significant bits (at least one).
        let bits = (usize::BITS - len.leading_zeros()) as usize;
        let varint_len = 1 + bits.saturating_sub(1) / 7;
        let pad = (ALIGN - (self.pos + 1 + varint_len) % ALIGN) % ALIGN;
        self.put_bytes_with(pad, |r| {
            r.fill(0);
            Ok(())
        })?;
        self.put_bytes_with(len, fill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn frame_round_trip_and_errors() {
        let mut buf = [0u8; 32];
        buf[HEADER_LEN..HEADER_LEN + 3].copy_from_slice(&[7, 8, 9]);
        let n = finish_frame(&mut buf, 3).unwrap();
        assert_eq!(n, 17);
        assert_eq!(split_frame(&buf[..n]).unwrap(), &[7, 8, 9]);
        assert_eq!(split_frame(&buf[..n - 1]), Err(ModelError::Truncated));
        assert_eq!(split_frame(&buf[..n + 1]), Err(ModelError::TrailingBytes));
        assert_eq!(split_frame(b"PUC"), Err(ModelError::Truncated));
        assert_eq!(split_frame(b"PUX"), Err(ModelError::BadMagic));
        assert_eq!(split_frame(b""), Err(ModelError::Truncated));
        for version in [4, 6] {
            let mut bad = buf;
            bad[4] = version;
            assert_eq!(split_frame(&bad[..n]), Err(ModelError::UnsupportedVersion));
        }
        let mut bad = buf;
        bad[11] ^= 1;
        assert_eq!(split_frame(&bad[..n]), Err(ModelError::ChecksumMismatch));
        assert_eq!(
            finish_frame(&mut buf[..16], 3),
            Err(ModelError::BufferTooSmall)
        );
    }

    #[test]
    fn errors_display() {
        extern crate std;
        use std::string::ToString;
        assert!(ModelError::ChecksumMismatch.to_string().contains("CRC"));
    }
}
