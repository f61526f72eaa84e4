//! A frame as it leaves the camera or a recording: raw bytes in the camera's own pixel format
//! (GREY, YUYV, MJPEG, RGB24), with its sequence number and capture time; the checks that
//! reject corrupt frames, the decoding of those bytes to the grey image that recipes work on,
//! and the encoders that make such bytes from a grey image (for recordings and tests).
//!
//! MJPEG frames from UVC cameras usually carry no Huffman tables (DHT): the USB video class
//! says the standard tables of JPEG Annex K apply. [`Decoder`] inserts them when a frame
//! lacks them, and [`encode`] leaves them out, as such a camera would.

use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Pixel formats the daemon can capture, record and decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum PixelFormat {
    /// 8-bit luminance, one byte per pixel.
    Grey,
    /// 4:2:2 packed Y0 U Y1 V; the grey image is the Y plane.
    Yuyv,
    /// Motion JPEG: one baseline JPEG per frame, often without Huffman tables.
    Mjpeg,
    /// 8-bit R G B, used for image files.
    Rgb24,
}

impl PixelFormat {
    /// All formats, in the order the config and `devices` list them.
    pub const ALL: [PixelFormat; 4] = [
        PixelFormat::Grey,
        PixelFormat::Yuyv,
        PixelFormat::Mjpeg,
        PixelFormat::Rgb24,
    ];

    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Grey => *b"GREY",
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Mjpeg => *b"MJPG",
            PixelFormat::Rgb24 => *b"RGB3",
        }
    }

    /// The format of a V4L2 four-character code, if the daemon can decode it.
    pub fn from_fourcc(code: [u8; 4]) -> Option<PixelFormat> {
        match &code {
            b"GREY" => Some(PixelFormat::Grey),
            b"YUYV" => Some(PixelFormat::Yuyv),
            b"MJPG" | b"JPEG" => Some(PixelFormat::Mjpeg),
            b"RGB3" => Some(PixelFormat::Rgb24),
            _ => None,
        }
    }

    /// The name used in the config and in recording indexes (`GREY`, `YUYV`, `MJPEG`, `RGB24`).
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Grey => "GREY",
            PixelFormat::Yuyv => "YUYV",
            PixelFormat::Mjpeg => "MJPEG",
            PixelFormat::Rgb24 => "RGB24",
        }
    }

    /// The format named `name` (as written by [`PixelFormat::name`], any case).
    pub fn from_name(name: &str) -> Option<PixelFormat> {
        PixelFormat::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(name))
    }

    /// Bytes of one tightly packed frame, `None` for compressed formats.
    pub fn frame_len(self, width: u32, height: u32) -> Option<usize> {
        let pixels = width as usize * height as usize;
        match self {
            PixelFormat::Grey => Some(pixels),
            PixelFormat::Yuyv => Some(pixels * 2),
            PixelFormat::Rgb24 => Some(pixels * 3),
            PixelFormat::Mjpeg => None,
        }
    }

    /// File extension for a recorded frame in this format.
    pub fn extension(self) -> &'static str {
        match self {
            PixelFormat::Grey => "grey",
            PixelFormat::Yuyv => "yuyv",
            PixelFormat::Mjpeg => "mjpeg",
            PixelFormat::Rgb24 => "rgb",
        }
    }
}

impl std::fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Frames of more pixels than this are refused before anything is allocated for them, unless
/// `[pipeline]` `max_frame_pixels` says otherwise: 40 million is an 8K frame with room to
/// spare, and keeps a frame's buffers (raw bytes, grey image, detection scratch) far from
/// what a small machine can allocate. A file header that claims more is refused in
/// milliseconds instead of aborting the process when the allocation fails.
pub const DEFAULT_MAX_FRAME_PIXELS: u64 = 40_000_000;

/// Refuses a `width`×`height` frame of more than `max_pixels` pixels, naming the config key
/// that sets the limit.
///
/// ```
/// use honeycombd::source::frame::check_pixels;
/// assert!(check_pixels(1920, 1080, 40_000_000).is_ok());
/// let err = check_pixels(20_000, 20_000, 40_000_000).unwrap_err();
/// assert!(err.to_string().starts_with("20000x20000 is 400000000 pixels"), "{err}");
/// ```
pub fn check_pixels(width: u32, height: u32, max_pixels: u64) -> Result<(), FrameError> {
    let pixels = width as u64 * height as u64;
    if pixels > max_pixels {
        return Err(FrameError::TooLarge {
            width,
            height,
            max_pixels,
        });
    }
    Ok(())
}

/// One captured frame, still in the camera's pixel format.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// Sequence number given by the source, increasing with every captured frame.
    pub seq: u64,
    /// Capture time in microseconds (CLOCK_MONOTONIC for live capture, as recorded for replay).
    pub timestamp_us: u64,
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Exactly the bytes the driver filled (`bytesused`), never the whole mapped buffer.
    pub data: Vec<u8>,
}

/// Why a frame's bytes could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("{format} frame of {width}x{height} needs {expected} bytes, got {got}")]
    WrongSize {
        format: PixelFormat,
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("MJPEG frame is corrupt: {0}")]
    BadJpeg(String),
    #[error("zero-size frame")]
    Empty,
    #[error("{width}x{height} is {} pixels, more than the limit of {max_pixels} (`pipeline.max_frame_pixels`)", *width as u64 * *height as u64)]
    TooLarge {
        width: u32,
        height: u32,
        max_pixels: u64,
    },
}

impl RawFrame {
    /// Decodes the frame to a grey image (a convenience over [`Decoder`] for one-off use).
    pub fn to_gray(&self) -> Result<GrayImage, FrameError> {
        let mut out = GrayImage::new(0, 0);
        Decoder::new().decode(self, &mut out)?;
        Ok(out)
    }

    /// Decodes the frame into `out`, reusing its allocation when the size is unchanged.
    pub fn to_gray_into(&self, out: &mut GrayImage) -> Result<(), FrameError> {
        Decoder::new().decode(self, out)
    }

    /// The cheap checks a source runs before handing a frame on; see [`validate`].
    pub fn validate(&self) -> Result<(), FrameError> {
        validate(self.format, self.width, self.height, &self.data)
    }
}

/// Checks that `data` can be a whole frame of `format` and size `width`×`height` without
/// decoding it: raw formats must have exactly their size; MJPEG must start with SOI, end with
/// EOI (trailing zero padding allowed, as some UVC cameras send), and its SOF must give the
/// same size. This catches the truncated and garbled frames cameras deliver, in particular the
/// first one after stream-on.
pub fn validate(
    format: PixelFormat,
    width: u32,
    height: u32,
    data: &[u8],
) -> Result<(), FrameError> {
    if width == 0 || height == 0 || data.is_empty() {
        return Err(FrameError::Empty);
    }
    match format.frame_len(width, height) {
        Some(expected) if data.len() != expected => Err(FrameError::WrongSize {
            format,
            width,
            height,
            expected,
            got: data.len(),
        }),
        Some(_) => Ok(()),
        None => {
            let header = scan_jpeg(data)?;
            if (header.width, header.height) != (width, height) {
                return Err(FrameError::BadJpeg(format!(
                    "its header says {}x{}, the stream is {width}x{height}",
                    header.width, header.height
                )));
            }
            Ok(())
        }
    }
}

/// Decodes raw frames to grey images, keeping its scratch buffer between frames so that the
/// steady state allocates nothing beyond what the JPEG decoder needs internally.
#[derive(Debug)]
pub struct Decoder {
    /// An MJPEG frame with the standard Huffman tables spliced in.
    jpeg: Vec<u8>,
    /// Larger frames are refused before their grey image is allocated.
    max_pixels: u64,
}

impl Default for Decoder {
    fn default() -> Decoder {
        Decoder::with_max_pixels(DEFAULT_MAX_FRAME_PIXELS)
    }
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// A decoder that refuses frames of more than `max_pixels` pixels (the config's limit).
    pub fn with_max_pixels(max_pixels: u64) -> Decoder {
        Decoder {
            jpeg: Vec::new(),
            max_pixels,
        }
    }

    /// Decodes `frame` into `out`, resizing `out` only when the frame size changes. GREY is
    /// copied, YUYV gives its Y bytes, RGB24 its BT.601 luma, MJPEG its luma channel.
    /// The frame is checked with [`validate`] first, so corrupt frames give an error, never
    /// a half-decoded image.
    ///
    /// ```
    /// use honeycombd::source::frame::{Decoder, PixelFormat, RawFrame};
    /// use imageproc::gray_image;
    ///
    /// // A 2x2 YUYV frame: Y0 U Y1 V per pixel pair.
    /// let frame = RawFrame {
    ///     seq: 0,
    ///     timestamp_us: 0,
    ///     format: PixelFormat::Yuyv,
    ///     width: 2,
    ///     height: 2,
    ///     data: vec![10, 128, 20, 128, 30, 128, 40, 128],
    /// };
    /// let mut gray = image::GrayImage::new(0, 0);
    /// Decoder::new().decode(&frame, &mut gray).unwrap();
    /// assert_eq!(gray, gray_image!(10, 20; 30, 40));
    /// ```
    pub fn decode(&mut self, frame: &RawFrame, out: &mut GrayImage) -> Result<(), FrameError> {
        check_pixels(frame.width, frame.height, self.max_pixels)?;
        frame.validate()?;
        let (width, height) = (frame.width, frame.height);
        if out.dimensions() != (width, height) {
            *out = GrayImage::new(width, height);
        }
        let data = &frame.data;
        match frame.format {
            PixelFormat::Grey => out.as_mut().copy_from_slice(data),
            PixelFormat::Yuyv => {
                // Sixteen pixels per step as 16-bit words cut to their low (Y) byte: written
                // so, with fixed-size arrays, the compiler packs them with vector instructions
                // (SSE2 pand + packuswb) instead of moving one byte at a time.
                let mut dst = out.as_mut().chunks_exact_mut(16);
                let mut src = data.chunks_exact(32);
                for (d, s) in (&mut dst).zip(&mut src) {
                    let d: &mut [u8; 16] = d.try_into().expect("16-byte chunk");
                    let s: &[u8; 32] = s.try_into().expect("32-byte chunk");
                    let mut words = [0u16; 16];
                    for (i, w) in words.iter_mut().enumerate() {
                        *w = u16::from_le_bytes([s[2 * i], s[2 * i + 1]]);
                    }
                    for (y, w) in d.iter_mut().zip(words) {
                        *y = w as u8;
                    }
                }
                let rest = src.remainder().chunks_exact(2);
                for (d, pair) in dst.into_remainder().iter_mut().zip(rest) {
                    *d = pair[0];
                }
            }
            PixelFormat::Rgb24 => {
                for (dst, px) in out.as_mut().iter_mut().zip(data.chunks_exact(3)) {
                    *dst = rgb_to_luma(px[0], px[1], px[2]);
                }
            }
            PixelFormat::Mjpeg => self.decode_jpeg(data, out)?,
        }
        Ok(())
    }

    fn decode_jpeg(&mut self, data: &[u8], out: &mut GrayImage) -> Result<(), FrameError> {
        let header = scan_jpeg(data)?;
        let jpeg: &[u8] = if header.has_huffman_tables {
            data
        } else {
            self.jpeg.clear();
            self.jpeg.extend_from_slice(&data[..header.sos_offset]);
            self.jpeg.extend_from_slice(standard_dht_segment());
            self.jpeg.extend_from_slice(&data[header.sos_offset..]);
            &self.jpeg
        };
        let options = zune_core::options::DecoderOptions::default()
            .jpeg_set_out_colorspace(zune_core::colorspace::ColorSpace::Luma)
            .set_max_width(header.width as usize)
            .set_max_height(header.height as usize);
        let mut decoder = zune_jpeg::JpegDecoder::new_with_options(
            zune_core::bytestream::ZCursor::new(jpeg),
            options,
        );
        decoder
            .decode_headers()
            .map_err(|e| FrameError::BadJpeg(e.to_string()))?;
        let expected = out.as_raw().len();
        if decoder.output_buffer_size() != Some(expected) {
            return Err(FrameError::BadJpeg(format!(
                "decoder output is {:?} bytes, the frame needs {expected}",
                decoder.output_buffer_size()
            )));
        }
        decoder
            .decode_into(out.as_mut())
            .map_err(|e| FrameError::BadJpeg(e.to_string()))
    }
}

/// ITU-R BT.601 luma, the weights cameras and OpenCV use for RGB → grey.
pub fn rgb_to_luma(r: u8, g: u8, b: u8) -> u8 {
    ((r as u32 * 299 + g as u32 * 587 + b as u32 * 114 + 500) / 1000) as u8
}

/// Encodes a grey image in `format`, as a camera delivering that image would: GREY as is,
/// YUYV with neutral chroma (U = V = 128), RGB24 with R = G = B, MJPEG as a baseline JPEG of
/// quality 95 *without* Huffman tables, as UVC cameras send it.
///
/// ```
/// use honeycombd::source::frame::{encode, PixelFormat};
/// use imageproc::gray_image;
///
/// let gray = gray_image!(10, 20; 30, 40);
/// assert_eq!(encode(&gray, PixelFormat::Yuyv), vec![10, 128, 20, 128, 30, 128, 40, 128]);
/// ```
pub fn encode(gray: &GrayImage, format: PixelFormat) -> Vec<u8> {
    match format {
        PixelFormat::Grey => gray.as_raw().clone(),
        PixelFormat::Yuyv => gray.as_raw().iter().flat_map(|&y| [y, 128]).collect(),
        PixelFormat::Rgb24 => gray.as_raw().iter().flat_map(|&y| [y, y, y]).collect(),
        PixelFormat::Mjpeg => {
            let mut jpeg = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
                .encode(
                    gray.as_raw(),
                    gray.width(),
                    gray.height(),
                    image::ExtendedColorType::L8,
                )
                .expect("encoding a grey image into memory cannot fail");
            strip_huffman_tables(&jpeg)
        }
    }
}

/// What [`scan_jpeg`] learns from the marker segments before the first scan.
struct JpegHeader {
    width: u32,
    height: u32,
    has_huffman_tables: bool,
    /// Where the SOS marker starts: the standard tables go in front of it.
    sos_offset: usize,
}

const SOI: u8 = 0xD8;
const EOI: u8 = 0xD9;
const SOS: u8 = 0xDA;
const DHT: u8 = 0xC4;

/// Checks that `data` is a whole JPEG (SOI, segments up to a frame header, EOI at the end)
/// and gives its size from the frame header, without decoding it: JPEG decoders return the
/// part of a truncated file they could read as if it were the image.
///
/// ```
/// use honeycombd::source::frame::jpeg_size;
/// let mut jpeg = Vec::new();
/// image::codecs::jpeg::JpegEncoder::new(&mut jpeg)
///     .encode_image(&image::GrayImage::new(16, 8))
///     .unwrap();
/// assert_eq!(jpeg_size(&jpeg).unwrap(), (16, 8));
/// assert!(jpeg_size(&jpeg[..jpeg.len() - 40]).is_err());
/// ```
pub fn jpeg_size(data: &[u8]) -> Result<(u32, u32), FrameError> {
    let header = scan_jpeg(data)?;
    Ok((header.width, header.height))
}

/// Walks the marker segments of a JPEG up to its first scan, checking SOI, EOI and that the
/// segments fit in the buffer.
fn scan_jpeg(data: &[u8]) -> Result<JpegHeader, FrameError> {
    let bad = |what: &str| FrameError::BadJpeg(what.to_string());
    if data.len() < 4 || data[0] != 0xFF || data[1] != SOI {
        return Err(bad("no start-of-image marker"));
    }
    let end = data.len() - data.iter().rev().take_while(|&&b| b == 0).count();
    if end < 4 || data[end - 2] != 0xFF || data[end - 1] != EOI {
        return Err(bad("no end-of-image marker: the frame is truncated"));
    }
    let mut size = None;
    let mut has_huffman_tables = false;
    let mut pos = 2;
    loop {
        if pos + 4 > end || data[pos] != 0xFF {
            return Err(bad(
                "marker segments run past the end before the first scan",
            ));
        }
        let marker = data[pos + 1];
        if marker == 0xFF {
            // Fill byte before a marker.
            pos += 1;
            continue;
        }
        let length = u16::from_be_bytes([data[pos + 2], data[pos + 3]]) as usize;
        if length < 2 || pos + 2 + length > end {
            return Err(bad("a marker segment runs past the end of the frame"));
        }
        match marker {
            SOS => break,
            DHT => has_huffman_tables = true,
            // SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC).
            0xC0..=0xCF if marker != 0xC8 && marker != 0xCC => {
                if length < 8 {
                    return Err(bad("short frame header"));
                }
                let s = &data[pos + 4..];
                let height = u16::from_be_bytes([s[1], s[2]]) as u32;
                let width = u16::from_be_bytes([s[3], s[4]]) as u32;
                size = Some((width, height));
            }
            _ => {}
        }
        pos += 2 + length;
    }
    let (width, height) = size.ok_or_else(|| bad("no frame header (SOF) before the scan"))?;
    Ok(JpegHeader {
        width,
        height,
        has_huffman_tables,
        sos_offset: pos,
    })
}

/// Removes the DHT segments of a JPEG (one that uses the standard tables).
fn strip_huffman_tables(jpeg: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(jpeg.len());
    out.extend_from_slice(&jpeg[..2]);
    let mut pos = 2;
    while pos + 4 <= jpeg.len() && jpeg[pos] == 0xFF && jpeg[pos + 1] != SOS {
        let length = u16::from_be_bytes([jpeg[pos + 2], jpeg[pos + 3]]) as usize;
        if jpeg[pos + 1] != DHT {
            out.extend_from_slice(&jpeg[pos..pos + 2 + length]);
        }
        pos += 2 + length;
    }
    out.extend_from_slice(&jpeg[pos..]);
    out
}

/// The four Huffman tables of JPEG Annex K.3 (ITU-T T.81), which UVC MJPEG implies when a
/// frame has none: (class << 4 | id, code counts per length 1..16, symbols).
const STANDARD_TABLES: [(u8, [u8; 16], &[u8]); 4] = [
    (
        0x00,
        [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
        &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
    ),
    (
        0x01,
        [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0],
        &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
    ),
    (
        0x10,
        [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D],
        &[
            0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51,
            0x61, 0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1,
            0x15, 0x52, 0xD1, 0xF0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18,
            0x19, 0x1A, 0x25, 0x26, 0x27, 0x28, 0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39,
            0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57,
            0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74, 0x75,
            0x76, 0x77, 0x78, 0x79, 0x7A, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x92,
            0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7,
            0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3,
            0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8,
            0xD9, 0xDA, 0xE1, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF1, 0xF2,
            0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
        ],
    ),
    (
        0x11,
        [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77],
        &[
            0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07,
            0x61, 0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09,
            0x23, 0x33, 0x52, 0xF0, 0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25,
            0xF1, 0x17, 0x18, 0x19, 0x1A, 0x26, 0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38,
            0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56,
            0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74,
            0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
            0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5,
            0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA,
            0xC2, 0xC3, 0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6,
            0xD7, 0xD8, 0xD9, 0xDA, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF2,
            0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
        ],
    ),
];

/// One DHT marker segment holding the four standard tables.
fn standard_dht_segment() -> &'static [u8] {
    static SEGMENT: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    SEGMENT.get_or_init(|| {
        let body: usize = STANDARD_TABLES.iter().map(|t| 17 + t.2.len()).sum();
        let mut segment = vec![0xFF, DHT];
        segment.extend_from_slice(&((body + 2) as u16).to_be_bytes());
        for (class_id, counts, symbols) in STANDARD_TABLES {
            debug_assert_eq!(
                counts.iter().map(|&c| c as usize).sum::<usize>(),
                symbols.len()
            );
            segment.push(class_id);
            segment.extend_from_slice(&counts);
            segment.extend_from_slice(symbols);
        }
        segment
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small image with structure at every scale, so JPEG coding is exercised.
    fn pattern(width: u32, height: u32) -> GrayImage {
        GrayImage::from_fn(width, height, |x, y| {
            image::Luma([
                ((x * 7 + y * 13) % 256) as u8 ^ if (x / 8 + y / 8) % 2 == 0 { 0 } else { 0x80 }
            ])
        })
    }

    fn raw(format: PixelFormat, width: u32, height: u32, data: Vec<u8>) -> RawFrame {
        RawFrame {
            seq: 0,
            timestamp_us: 0,
            format,
            width,
            height,
            data,
        }
    }

    #[test]
    fn grey_yuyv_rgb_round_trip_exactly() {
        let gray = pattern(24, 10);
        for format in [PixelFormat::Grey, PixelFormat::Yuyv, PixelFormat::Rgb24] {
            let frame = raw(format, 24, 10, encode(&gray, format));
            assert_eq!(frame.to_gray().unwrap(), gray, "{format}");
        }
    }

    #[test]
    fn yuyv_gives_every_y_byte_whatever_the_frame_length() {
        // Lengths around the 16-pixel step, so both the shuffled part and the rest are used.
        for (w, h) in [(2, 1), (8, 2), (16, 1), (18, 5), (34, 3), (64, 7)] {
            let data: Vec<u8> = (0..w * h * 2).map(|i| (i * 37 % 251) as u8).collect();
            let mut out = GrayImage::new(0, 0);
            Decoder::new()
                .decode(&raw(PixelFormat::Yuyv, w, h, data.clone()), &mut out)
                .unwrap();
            let want: Vec<u8> = data.iter().step_by(2).copied().collect();
            assert_eq!(out.as_raw(), &want, "{w}x{h}");
        }
    }

    #[test]
    fn rgb24_gives_bt601_luma() {
        let frame = raw(PixelFormat::Rgb24, 2, 1, vec![255, 0, 0, 0, 0, 255]);
        assert_eq!(frame.to_gray().unwrap().as_raw(), &vec![76, 29]);
    }

    #[test]
    fn mjpeg_is_encoded_without_huffman_tables_and_decodes_with_the_standard_ones() {
        let gray = pattern(64, 48);
        let bytes = encode(&gray, PixelFormat::Mjpeg);
        let header = scan_jpeg(&bytes).unwrap();
        assert!(!header.has_huffman_tables);
        assert_eq!((header.width, header.height), (64, 48));
        // The same image with the encoder's own tables, decoded by the image crate.
        let mut with_tables = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut with_tables, 95)
            .encode(gray.as_raw(), 64, 48, image::ExtendedColorType::L8)
            .unwrap();
        let reference = image::load_from_memory(&with_tables).unwrap().into_luma8();
        let decoded = raw(PixelFormat::Mjpeg, 64, 48, bytes).to_gray().unwrap();
        assert_eq!(decoded, reference);
        let worst = decoded
            .as_raw()
            .iter()
            .zip(gray.as_raw())
            .map(|(&a, &b)| a.abs_diff(b))
            .max()
            .unwrap();
        assert!(worst < 40, "quality 95 JPEG differs by {worst}");
    }

    #[test]
    fn colour_mjpeg_with_tables_gives_its_luma() {
        let rgb = image::RgbImage::from_fn(32, 16, |x, _| image::Rgb([(x * 8) as u8, 100, 50]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 100)
            .encode(rgb.as_raw(), 32, 16, image::ExtendedColorType::Rgb8)
            .unwrap();
        let gray = raw(PixelFormat::Mjpeg, 32, 16, jpeg).to_gray().unwrap();
        for (x, _, p) in gray.enumerate_pixels() {
            let want = rgb_to_luma((x * 8) as u8, 100, 50);
            assert!(p[0].abs_diff(want) <= 6, "x={x}: {} vs {want}", p[0]);
        }
    }

    #[test]
    fn trailing_zero_padding_after_eoi_is_accepted() {
        let mut bytes = encode(&pattern(16, 16), PixelFormat::Mjpeg);
        bytes.extend_from_slice(&[0; 37]);
        raw(PixelFormat::Mjpeg, 16, 16, bytes).to_gray().unwrap();
    }

    #[test]
    fn truncated_mjpeg_is_rejected() {
        let bytes = encode(&pattern(64, 48), PixelFormat::Mjpeg);
        for cut in [3, 20, bytes.len() / 2, bytes.len() - 1] {
            let frame = raw(PixelFormat::Mjpeg, 64, 48, bytes[..cut].to_vec());
            let err = frame.to_gray().unwrap_err();
            assert!(matches!(err, FrameError::BadJpeg(_)), "cut {cut}: {err}");
        }
    }

    #[test]
    fn mjpeg_without_soi_or_of_another_size_is_rejected() {
        let bytes = encode(&pattern(64, 48), PixelFormat::Mjpeg);
        let err = raw(PixelFormat::Mjpeg, 64, 48, bytes[2..].to_vec())
            .to_gray()
            .unwrap_err();
        assert!(err.to_string().contains("start-of-image"), "{err}");
        let err = raw(PixelFormat::Mjpeg, 64, 40, bytes)
            .to_gray()
            .unwrap_err();
        assert!(err.to_string().contains("64x48"), "{err}");
    }

    #[test]
    fn garbage_between_soi_and_eoi_is_rejected() {
        let mut bytes = vec![0xFF, SOI];
        bytes.extend(std::iter::repeat_n(0x55, 100));
        bytes.extend_from_slice(&[0xFF, EOI]);
        assert!(raw(PixelFormat::Mjpeg, 8, 8, bytes).to_gray().is_err());
    }

    #[test]
    fn raw_frames_of_the_wrong_size_are_rejected() {
        for (format, len) in [
            (PixelFormat::Grey, 15),
            (PixelFormat::Yuyv, 30),
            (PixelFormat::Yuyv, 34),
            (PixelFormat::Rgb24, 47),
        ] {
            let err = raw(format, 4, 4, vec![0; len]).to_gray().unwrap_err();
            assert!(
                matches!(err, FrameError::WrongSize { got, .. } if got == len),
                "{format}: {err}"
            );
        }
        assert_eq!(
            raw(PixelFormat::Grey, 0, 4, vec![]).to_gray(),
            Err(FrameError::Empty)
        );
    }

    #[test]
    fn decoder_reuses_the_output_and_follows_size_changes() {
        let mut decoder = Decoder::new();
        let mut out = GrayImage::new(0, 0);
        let a = pattern(16, 8);
        decoder
            .decode(
                &raw(PixelFormat::Grey, 16, 8, encode(&a, PixelFormat::Grey)),
                &mut out,
            )
            .unwrap();
        let ptr = out.as_raw().as_ptr();
        decoder
            .decode(
                &raw(PixelFormat::Yuyv, 16, 8, encode(&a, PixelFormat::Yuyv)),
                &mut out,
            )
            .unwrap();
        assert_eq!(out.as_raw().as_ptr(), ptr);
        assert_eq!(out, a);
        let b = pattern(8, 8);
        decoder
            .decode(
                &raw(PixelFormat::Grey, 8, 8, encode(&b, PixelFormat::Grey)),
                &mut out,
            )
            .unwrap();
        assert_eq!(out, b);
    }

    #[test]
    fn format_names_round_trip() {
        for f in PixelFormat::ALL {
            assert_eq!(PixelFormat::from_name(f.name()), Some(f));
            assert_eq!(PixelFormat::from_fourcc(f.fourcc()), Some(f));
        }
        assert_eq!(PixelFormat::from_name("mjpeg"), Some(PixelFormat::Mjpeg));
        assert_eq!(PixelFormat::from_name("NV12"), None);
    }
}
