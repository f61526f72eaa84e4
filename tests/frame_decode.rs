//! Decoding of camera-shaped buffers: what a UVC or CSI camera hands out, byte for byte,
//! including the ways such buffers go wrong.

use honeycombd::source::frame::{encode, validate, Decoder, FrameError, PixelFormat, RawFrame};
use image::GrayImage;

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

/// A 160x120 honeycomb-like grid of dark walls with a brightness ramp.
fn scene() -> GrayImage {
    GrayImage::from_fn(160, 120, |x, y| {
        let wall = (x + y / 2) % 20 < 3 || y % 17 < 2;
        image::Luma([if wall { 30 } else { 120 + (x / 2) as u8 }])
    })
}

/// Drops every DHT segment before the first scan, as UVC cameras do.
fn without_dht(jpeg: &[u8]) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    let mut pos = 2;
    while jpeg[pos + 1] != 0xDA {
        let len = u16::from_be_bytes([jpeg[pos + 2], jpeg[pos + 3]]) as usize;
        if jpeg[pos + 1] != 0xC4 {
            out.extend_from_slice(&jpeg[pos..pos + 2 + len]);
        }
        pos += 2 + len;
    }
    out.extend_from_slice(&jpeg[pos..]);
    out
}

#[test]
fn yuyv_with_real_chroma_gives_the_y_plane() {
    let gray = scene();
    // Chroma that varies, as from a colour sensor: it must not leak into the grey image.
    let data: Vec<u8> = gray
        .as_raw()
        .iter()
        .enumerate()
        .flat_map(|(i, &y)| [y, (i * 37 % 256) as u8])
        .collect();
    let mut out = GrayImage::new(0, 0);
    Decoder::new()
        .decode(&raw(PixelFormat::Yuyv, 160, 120, data), &mut out)
        .unwrap();
    assert_eq!(out, gray);
}

#[test]
fn colour_uvc_mjpeg_without_huffman_tables_decodes_to_its_luma() {
    let gray = scene();
    let rgb = image::RgbImage::from_fn(160, 120, |x, y| {
        let v = gray.get_pixel(x, y)[0];
        image::Rgb([v, v, v])
    });
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
        .encode(rgb.as_raw(), 160, 120, image::ExtendedColorType::Rgb8)
        .unwrap();
    let uvc = without_dht(&jpeg);
    assert!(uvc.len() < jpeg.len() - 400, "the tables were removed");
    let reference = image::load_from_memory(&jpeg).unwrap().into_luma8();
    let mut out = GrayImage::new(0, 0);
    Decoder::new()
        .decode(&raw(PixelFormat::Mjpeg, 160, 120, uvc), &mut out)
        .unwrap();
    let worst = out
        .as_raw()
        .iter()
        .zip(reference.as_raw())
        .map(|(&a, &b)| a.abs_diff(b))
        .max()
        .unwrap();
    // The image crate converts YCbCr to RGB and back to luma, we take Y: rounding only.
    assert!(worst <= 2, "luma differs by {worst}");
}

#[test]
fn one_decoder_handles_a_stream_of_mixed_good_and_bad_frames() {
    let gray = scene();
    let good = encode(&gray, PixelFormat::Mjpeg);
    let mut decoder = Decoder::new();
    let mut out = GrayImage::new(0, 0);
    let mut decoded = 0;
    let mut rejected = 0;
    for k in 0..12 {
        let data = match k % 4 {
            // The first frame after stream-on: a buffer of stale bytes.
            0 => vec![0x5A; good.len()],
            // Cut short, then a good one, then one padded with zeros to the buffer size.
            1 => good[..good.len() - 100].to_vec(),
            2 => good.clone(),
            _ => {
                let mut padded = good.clone();
                padded.resize(good.len() + 4096, 0);
                padded
            }
        };
        match decoder.decode(&raw(PixelFormat::Mjpeg, 160, 120, data), &mut out) {
            Ok(()) => decoded += 1,
            Err(FrameError::BadJpeg(_)) => rejected += 1,
            Err(e) => panic!("unexpected {e}"),
        }
    }
    assert_eq!((decoded, rejected), (6, 6));
}

#[test]
fn validate_checks_without_decoding() {
    let gray = scene();
    for format in PixelFormat::ALL {
        let data = encode(&gray, format);
        validate(format, 160, 120, &data).unwrap();
        assert!(
            validate(format, 160, 120, &data[..data.len() - 3]).is_err(),
            "{format}"
        );
        assert!(validate(format, 160, 121, &data).is_err(), "{format}");
    }
    let err = validate(PixelFormat::Yuyv, 160, 120, &[0; 100]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "YUYV frame of 160x120 needs 38400 bytes, got 100"
    );
}
