//! Camera controls: the ones the config asks for, in the order a driver accepts them, and
//! enumeration with `VIDIOC_QUERYCTRL` (the `v4l` crate's `query_controls` panics on control
//! types it does not know; vivid has several).

use super::CameraConfig;
use std::io;
use std::os::raw::c_void;
use std::path::Path;
use v4l::v4l_sys::*;

impl CameraConfig {
    /// The controls to set, in order: the automatic modes first (a manual value is refused
    /// while its automatic mode is on), then the values, then the named extras.
    pub(super) fn control_requests(&self) -> Vec<(ControlKey, i64)> {
        let mut out = Vec::new();
        let manual_exposure = self.auto_exposure == Some(false) || self.exposure.is_some();
        if manual_exposure {
            out.push((
                ControlKey::Id(V4L2_CID_EXPOSURE_AUTO),
                v4l2_exposure_auto_type_V4L2_EXPOSURE_MANUAL as i64,
            ));
        } else if self.auto_exposure == Some(true) {
            out.push((
                ControlKey::Id(V4L2_CID_EXPOSURE_AUTO),
                v4l2_exposure_auto_type_V4L2_EXPOSURE_APERTURE_PRIORITY as i64,
            ));
        }
        if self.white_balance.is_some() {
            out.push((ControlKey::Id(V4L2_CID_AUTO_WHITE_BALANCE), 0));
        }
        if self.focus.is_some() {
            out.push((ControlKey::Id(V4L2_CID_FOCUS_AUTO), 0));
        }
        for (id, value) in [
            (V4L2_CID_EXPOSURE_ABSOLUTE, self.exposure),
            (V4L2_CID_GAIN, self.gain),
            (V4L2_CID_WHITE_BALANCE_TEMPERATURE, self.white_balance),
            (V4L2_CID_FOCUS_ABSOLUTE, self.focus),
        ] {
            if let Some(v) = value {
                out.push((ControlKey::Id(id), v));
            }
        }
        for (name, &v) in &self.controls {
            out.push((ControlKey::Name(name.clone()), v));
        }
        out
    }
}

/// A control as the config names it.
#[derive(Debug, Clone)]
pub(super) enum ControlKey {
    Id(u32),
    Name(String),
}

/// One control a device offers, from `VIDIOC_QUERYCTRL`.
#[derive(Debug, Clone)]
pub struct ControlInfo {
    pub id: u32,
    /// The name as the driver gives it (`Exposure Time, Absolute`).
    pub label: String,
    /// The name the config uses: lower case, words joined by `_` (`exposure_time_absolute`).
    pub name: String,
    pub kind: &'static str,
    pub minimum: i64,
    pub maximum: i64,
    pub step: i64,
    pub default: i64,
    /// The current value, when it can be read.
    pub value: Option<i64>,
    pub read_only: bool,
    pub inactive: bool,
    /// Menu entries (index, name) for menu controls.
    pub menu: Vec<(u32, String)>,
}

/// The config name of a driver's control label: `Exposure Time, Absolute` →
/// `exposure_time_absolute`.
pub fn control_name(label: &str) -> String {
    label
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(|w| w.to_ascii_lowercase())
        .collect::<Vec<_>>()
        .join("_")
}

fn c_string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// The value controls of the open device `fd`, in driver order (control classes, buttons and
/// compound controls left out: the config cannot set them).
pub fn query_controls(fd: i32) -> Vec<ControlInfo> {
    let mut out = Vec::new();
    let mut id = 0u32;
    loop {
        // SAFETY: v4l2_queryctrl is plain data; all-zero is a valid value.
        let mut q: v4l2_queryctrl = unsafe { std::mem::zeroed() };
        q.id = id | V4L2_CTRL_FLAG_NEXT_CTRL;
        // SAFETY: the ioctl writes at most size_of::<v4l2_queryctrl>() bytes into `q`.
        if unsafe {
            v4l::v4l2::ioctl(
                fd,
                v4l::v4l2::vidioc::VIDIOC_QUERYCTRL,
                &mut q as *mut _ as *mut c_void,
            )
        }
        .is_err()
        {
            return out;
        }
        id = q.id;
        let kind = match q.type_ {
            1 => "int",
            2 => "bool",
            3 => "menu",
            9 => "intmenu",
            _ => continue,
        };
        if q.flags & V4L2_CTRL_FLAG_DISABLED != 0 {
            continue;
        }
        let label = c_string(&q.name);
        let mut menu = Vec::new();
        if kind == "menu" || kind == "intmenu" {
            for index in q.minimum.max(0)..=q.maximum.max(0) {
                // SAFETY: as above, plain data.
                let mut m: v4l2_querymenu = unsafe { std::mem::zeroed() };
                m.id = q.id;
                m.index = index as u32;
                // SAFETY: the ioctl fills `m`; drivers may refuse indexes inside the range.
                if unsafe {
                    v4l::v4l2::ioctl(
                        fd,
                        v4l::v4l2::vidioc::VIDIOC_QUERYMENU,
                        &mut m as *mut _ as *mut c_void,
                    )
                }
                .is_ok()
                {
                    // SAFETY: the union member follows from the control type.
                    let text = unsafe {
                        if kind == "menu" {
                            c_string(&m.__bindgen_anon_1.name)
                        } else {
                            { m.__bindgen_anon_1.value }.to_string()
                        }
                    };
                    menu.push((m.index, text));
                }
            }
        }
        out.push(ControlInfo {
            id: q.id,
            name: control_name(&label),
            label,
            kind,
            minimum: q.minimum as i64,
            maximum: q.maximum as i64,
            step: q.step as i64,
            default: q.default_value as i64,
            value: get_control(fd, q.id).ok(),
            read_only: q.flags & V4L2_CTRL_FLAG_READ_ONLY != 0,
            inactive: q.flags & V4L2_CTRL_FLAG_INACTIVE != 0,
            menu,
        });
    }
}

fn get_control(fd: i32, id: u32) -> io::Result<i64> {
    let mut c = v4l2_control { id, value: 0 };
    // SAFETY: the ioctl reads and writes one v4l2_control.
    unsafe {
        v4l::v4l2::ioctl(
            fd,
            v4l::v4l2::vidioc::VIDIOC_G_CTRL,
            &mut c as *mut _ as *mut c_void,
        )
    }?;
    Ok(c.value as i64)
}

fn set_control(fd: i32, id: u32, value: i64) -> io::Result<()> {
    let mut c = v4l2_control {
        id,
        value: value as i32,
    };
    // SAFETY: the ioctl reads and writes one v4l2_control.
    unsafe {
        v4l::v4l2::ioctl(
            fd,
            v4l::v4l2::vidioc::VIDIOC_S_CTRL,
            &mut c as *mut _ as *mut c_void,
        )
    }
}

/// Sets the configured controls on `fd` and reads each back; the error names the control and
/// what the device offers. A value the driver rounds (to its step) is logged, not refused.
pub(super) fn apply_controls(fd: i32, device: &Path, config: &CameraConfig) -> anyhow::Result<()> {
    let requests = config.control_requests();
    if requests.is_empty() {
        return Ok(());
    }
    let available = query_controls(fd);
    for (key, value) in requests {
        let found = available.iter().find(|c| match &key {
            ControlKey::Id(id) => c.id == *id,
            ControlKey::Name(name) => &c.name == name,
        });
        let Some(control) = found else {
            let wanted = match &key {
                ControlKey::Id(id) => format!("control {id:#x}"),
                ControlKey::Name(name) => format!("control `{name}`"),
            };
            let names: Vec<&str> = available.iter().map(|c| c.name.as_str()).collect();
            return Err(crate::input_error(format!(
                "{}: has no {wanted} (key camera.{}); its controls are: {}",
                device.display(),
                config_key_of(&key),
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            )));
        };
        if value < control.minimum || value > control.maximum {
            return Err(crate::input_error(format!(
                "{}: control `{}` = {value} is out of the device's range {}..={} (key camera.{})",
                device.display(),
                control.name,
                control.minimum,
                control.maximum,
                config_key_of(&key)
            )));
        }
        set_control(fd, control.id, value).map_err(|e| {
            crate::input_error(format!(
                "{}: cannot set control `{}` to {value}: {e}",
                device.display(),
                control.name
            ))
        })?;
        match get_control(fd, control.id) {
            Ok(now) if now == value => {
                log::info!("camera {}: {} = {now}", device.display(), control.name)
            }
            Ok(now) => log::warn!(
                "camera {}: {} asked {value}, the device holds {now}",
                device.display(),
                control.name
            ),
            Err(e) => log::warn!(
                "camera {}: {} set to {value}, cannot read it back: {e}",
                device.display(),
                control.name
            ),
        }
    }
    Ok(())
}

fn config_key_of(key: &ControlKey) -> String {
    match key {
        ControlKey::Name(name) => format!("controls.{name}"),
        ControlKey::Id(V4L2_CID_EXPOSURE_AUTO) => "auto_exposure".into(),
        ControlKey::Id(V4L2_CID_EXPOSURE_ABSOLUTE) => "exposure".into(),
        ControlKey::Id(V4L2_CID_GAIN) => "gain".into(),
        ControlKey::Id(V4L2_CID_AUTO_WHITE_BALANCE | V4L2_CID_WHITE_BALANCE_TEMPERATURE) => {
            "white_balance".into()
        }
        ControlKey::Id(_) => "focus".into(),
    }
}
