//! What a device offers: formats, sizes and frame rates, for `honeycombd devices` and for the
//! errors that name what was asked and what is there.

use std::io;
use v4l::video::Capture;

/// What a device offers for capture, for `honeycombd devices` and for error messages.
#[derive(Debug, Clone)]
pub struct FormatOffer {
    pub fourcc: String,
    pub description: String,
    /// Discrete sizes, or one `min..max` entry for stepwise sizes, each with its rates.
    pub sizes: Vec<(String, Vec<String>)>,
}

/// The capture formats of an open device with their sizes and frame rates.
pub fn query_formats(device: &v4l::Device) -> io::Result<Vec<FormatOffer>> {
    let mut out = Vec::new();
    for desc in device.enum_formats()? {
        let fourcc = String::from_utf8_lossy(&desc.fourcc.repr).into_owned();
        let mut sizes = Vec::new();
        for size in device.enum_framesizes(desc.fourcc).unwrap_or_default() {
            match size.size {
                v4l::framesize::FrameSizeEnum::Discrete(d) => {
                    let rates = device
                        .enum_frameintervals(desc.fourcc, d.width, d.height)
                        .unwrap_or_default()
                        .into_iter()
                        .map(|i| match i.interval {
                            v4l::frameinterval::FrameIntervalEnum::Discrete(f) => fps_text(f),
                            v4l::frameinterval::FrameIntervalEnum::Stepwise(s) => {
                                format!("{}..{}", fps_text(s.max), fps_text(s.min))
                            }
                        })
                        .collect();
                    sizes.push((format!("{}x{}", d.width, d.height), rates));
                }
                v4l::framesize::FrameSizeEnum::Stepwise(s) => sizes.push((
                    format!(
                        "{}x{}..{}x{} (step {}x{})",
                        s.min_width,
                        s.min_height,
                        s.max_width,
                        s.max_height,
                        s.step_width,
                        s.step_height
                    ),
                    Vec::new(),
                )),
            }
        }
        out.push(FormatOffer {
            fourcc,
            description: desc.description,
            sizes,
        });
    }
    Ok(out)
}

fn fps_text(interval: v4l::Fraction) -> String {
    if interval.numerator == 0 {
        return "?".into();
    }
    let fps = interval.denominator as f64 / interval.numerator as f64;
    if fps.fract() == 0.0 {
        format!("{fps:.0}")
    } else {
        format!("{fps:.2}")
    }
}
