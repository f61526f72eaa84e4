//! Grey images from image files and camera formats: colour is reduced to ITU-R BT.601 luma
//! (the weights of OpenCV's `cvtColor(..., COLOR_RGB2GRAY)`), so the recipes see the same grey
//! values as the published OpenCV script.

use crate::source::frame::rgb_to_luma;
use image::{DynamicImage, GrayImage, RgbImage};
use std::path::Path;

/// Reads a PNG, JPEG or PGM file and reduces it to grey with [`to_gray`]. The error is one
/// line that names the file and what is wrong with it (missing, empty, another format,
/// truncated or corrupt, zero-size, more than `max_pixels` pixels), for the tools to report
/// and for a replay of an image directory to count as a rejected frame. The size is read
/// from the file's header and checked before anything is decoded.
///
/// ```
/// use honeycombd::source::gray::read_image;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("empty.png");
/// std::fs::write(&path, b"").unwrap();
/// let error = read_image(&path, 1000).unwrap_err();
/// assert!(error.ends_with("empty.png: empty file, not an image"), "{error}");
/// image::GrayImage::new(40, 30).save(&path).unwrap();
/// assert!(read_image(&path, 1200).is_ok());
/// assert!(read_image(&path, 1199).unwrap_err().contains("40x30 is 1200 pixels"));
/// ```
pub fn read_image(path: &Path, max_pixels: u64) -> Result<GrayImage, String> {
    let fail = |what: String| format!("{}: {what}", path.display());
    let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read: {e}")))?;
    if bytes.is_empty() {
        return Err(fail("empty file, not an image".into()));
    }
    let format =
        image::guess_format(&bytes).map_err(|_| fail("not a PNG, JPEG or PGM image".into()))?;
    if !matches!(
        format,
        image::ImageFormat::Png | image::ImageFormat::Jpeg | image::ImageFormat::Pnm
    ) {
        return Err(fail(format!(
            "{format:?} images are not supported (PNG, JPEG or PGM)"
        )));
    }
    let corrupt = |e: String| {
        fail(format!(
            "cannot decode {format:?} image (truncated or corrupt?): {e}"
        ))
    };
    if format == image::ImageFormat::Jpeg {
        crate::source::frame::jpeg_size(&bytes).map_err(|e| corrupt(e.to_string()))?;
    }
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(&bytes), format);
    let (width, height) = reader()
        .into_dimensions()
        .map_err(|e| corrupt(e.to_string()))?;
    crate::source::frame::check_pixels(width, height, max_pixels)
        .map_err(|e| fail(e.to_string()))?;
    let img = reader().decode().map_err(|e| corrupt(e.to_string()))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(fail(format!(
            "zero-size image ({}x{})",
            img.width(),
            img.height()
        )));
    }
    Ok(to_gray(&img))
}

/// The grey image of a decoded image file: grey images as they are (16-bit ones scaled to 8
/// bits), colour ones through BT.601 luma, alpha ignored.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::source::gray::to_gray;
/// let rgb = image::RgbImage::from_raw(2, 1, vec![255, 0, 0, 10, 20, 30]).unwrap();
/// let gray = to_gray(&image::DynamicImage::ImageRgb8(rgb));
/// assert_eq!(gray, gray_image!(76, 18));
/// ```
pub fn to_gray(img: &DynamicImage) -> GrayImage {
    match img {
        DynamicImage::ImageLuma8(g) => g.clone(),
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA8(_)
        | DynamicImage::ImageLumaA16(_) => img.to_luma8(),
        other => {
            let mut out = GrayImage::new(0, 0);
            rgb_to_gray_into(&other.to_rgb8(), &mut out);
            out
        }
    }
}

/// BT.601 luma of an RGB image into `out`, reusing its allocation when the size is unchanged.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::source::gray::rgb_to_gray_into;
/// let rgb = image::RgbImage::from_raw(3, 1, vec![0, 255, 0, 0, 0, 255, 200, 200, 200]).unwrap();
/// let mut gray = image::GrayImage::new(0, 0);
/// rgb_to_gray_into(&rgb, &mut gray);
/// assert_eq!(gray, gray_image!(150, 29, 200));
/// ```
pub fn rgb_to_gray_into(rgb: &RgbImage, out: &mut GrayImage) {
    if out.dimensions() != rgb.dimensions() {
        *out = GrayImage::new(rgb.width(), rgb.height());
    }
    for (dst, px) in out.as_mut().iter_mut().zip(rgb.as_raw().chunks_exact(3)) {
        *dst = rgb_to_luma(px[0], px[1], px[2]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::frame::{FrameError, PixelFormat, RawFrame};
    use imageproc::gray_image;

    fn frame(format: PixelFormat, width: u32, height: u32, data: Vec<u8>) -> RawFrame {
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
    fn camera_formats_decode_to_the_same_grey() {
        let want = gray_image!(10, 200, 30; 40, 50, 250);
        let grey = frame(PixelFormat::Grey, 3, 2, want.as_raw().clone());
        assert_eq!(grey.to_gray().unwrap(), want);
        // YUYV: Y0 U Y1 V; only the Ys count.
        let mut yuyv = Vec::new();
        for &y in want.as_raw() {
            yuyv.extend_from_slice(&[y, 99]);
        }
        assert_eq!(
            frame(PixelFormat::Yuyv, 3, 2, yuyv).to_gray().unwrap(),
            want
        );
        let rgb: Vec<u8> = want.as_raw().iter().flat_map(|&v| [v, v, v]).collect();
        assert_eq!(
            frame(PixelFormat::Rgb24, 3, 2, rgb).to_gray().unwrap(),
            want
        );
    }

    #[test]
    fn mjpeg_decodes_close_to_the_original_and_corrupt_data_is_an_error() {
        let original = GrayImage::from_fn(32, 16, |x, _| image::Luma([(x * 8) as u8]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&original)
            .unwrap();
        let decoded = frame(PixelFormat::Mjpeg, 32, 16, jpeg.clone())
            .to_gray()
            .unwrap();
        assert_eq!(decoded.dimensions(), (32, 16));
        for (a, b) in decoded.pixels().zip(original.pixels()) {
            assert!((a.0[0] as i32 - b.0[0] as i32).abs() <= 6);
        }
        jpeg.truncate(jpeg.len() / 3);
        let err = frame(PixelFormat::Mjpeg, 32, 16, jpeg)
            .to_gray()
            .unwrap_err();
        assert!(matches!(err, FrameError::BadJpeg(_)), "{err:?}");
    }

    #[test]
    fn short_frames_are_rejected_not_read_past() {
        let err = frame(PixelFormat::Yuyv, 4, 4, vec![0; 10])
            .to_gray()
            .unwrap_err();
        assert!(matches!(
            err,
            FrameError::WrongSize {
                expected: 32,
                got: 10,
                ..
            }
        ));
        assert_eq!(
            frame(PixelFormat::Grey, 0, 4, vec![])
                .to_gray()
                .unwrap_err(),
            FrameError::Empty
        );
    }

    #[test]
    fn colour_files_use_bt601_and_grey_files_pass_through() {
        let rgb = RgbImage::from_raw(1, 1, vec![0, 0, 255]).unwrap();
        assert_eq!(to_gray(&DynamicImage::ImageRgb8(rgb)).as_raw(), &vec![29]);
        let g = gray_image!(1, 2; 3, 4);
        assert_eq!(to_gray(&DynamicImage::ImageLuma8(g.clone())), g);
    }
}
