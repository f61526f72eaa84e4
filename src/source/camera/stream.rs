//! One open, streaming device: format negotiation, mmap buffers, poll, dequeue and requeue,
//! and the checks that decide whether a dequeued buffer is a usable frame.

use super::controls::apply_controls;
use super::device::query_formats;
use super::{Absent, CameraConfig};
use crate::source::frame::PixelFormat;
use std::io;
use std::os::raw::c_void;
use std::time::Instant;
use v4l::v4l_sys::*;
use v4l::video::Capture;

/// An open, streaming device with its mapped buffers.
pub(super) struct Stream {
    /// Owns the fd below; it closes when the Stream is dropped, after the buffers are freed.
    _device: v4l::Device,
    fd: i32,
    pub(super) buffers: Vec<Mapped>,
    stride: usize,
    /// Buffers (with the seq of their frame) we hold because QBUF failed; queued again on
    /// the next poll.
    unqueued: Vec<(u64, u32)>,
    /// The first frame after STREAMON is often garbage (half-exposed, stale DMA): dropped.
    first_frame_pending: bool,
    /// When the driver last had a buffer ready (or the stream started), to tell a stall.
    pub(super) last_buffer_at: Instant,
    /// The frame rate the driver runs at (the configured one when it does not say).
    pub(super) fps: f64,
}

pub(super) struct Mapped {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mappings belong to the device fd the Stream owns and are only touched by the
// thread that owns the Stream.
unsafe impl Send for Stream {}

/// The buffer's capture time (CLOCK_MONOTONIC for the usual drivers), or now if it has none.
pub(super) fn timestamp_us(buf: &v4l2_buffer) -> u64 {
    let t = buf.timestamp;
    if t.tv_sec > 0 || t.tv_usec > 0 {
        return t.tv_sec as u64 * 1_000_000 + t.tv_usec as u64;
    }
    // SAFETY: clock_gettime writes one timespec.
    let mut now: libc::timespec = unsafe { std::mem::zeroed() };
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    now.tv_sec as u64 * 1_000_000 + now.tv_nsec as u64 / 1000
}

fn buffer_desc(index: u32) -> v4l2_buffer {
    // SAFETY: v4l2_buffer is plain data; all-zero is valid.
    let mut buf: v4l2_buffer = unsafe { std::mem::zeroed() };
    buf.index = index;
    buf.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = v4l2_memory_V4L2_MEMORY_MMAP;
    buf
}

impl Stream {
    /// Opens the device, negotiates, sets controls, maps and queues the buffers, streams on.
    pub(super) fn open(config: &CameraConfig, format: PixelFormat) -> anyhow::Result<Stream> {
        let path = &config.device;
        let device = v4l::Device::with_path(path).map_err(|e| {
            match e.raw_os_error() {
                // No node, or a node whose driver or device has gone: it may come (back).
                Some(libc::ENOENT | libc::ENODEV | libc::ENXIO) => {
                    anyhow::Error::new(Absent(e.to_string()))
                }
                _ => crate::input_error(format!("{}: cannot open: {e}", path.display())),
            }
        })?;
        let caps = device.query_caps().map_err(|e| {
            crate::input_error(format!("{}: not a V4L2 device: {e}", path.display()))
        })?;
        let wanted_caps = v4l::capability::Flags::VIDEO_CAPTURE | v4l::capability::Flags::STREAMING;
        if !caps.capabilities.contains(wanted_caps) {
            return Err(crate::input_error(format!(
                "{}: {} ({}) is not a streaming single-plane capture device",
                path.display(),
                caps.card,
                caps.driver
            )));
        }
        let offers = query_formats(&device).map_err(|e| {
            crate::input_error(format!("{}: cannot list formats: {e}", path.display()))
        })?;
        let fourcc = String::from_utf8_lossy(&format.fourcc()).into_owned();
        let Some(offer) = offers.iter().find(|o| {
            PixelFormat::from_fourcc(o.fourcc.as_bytes().try_into().unwrap_or_default())
                == Some(format)
        }) else {
            let list: Vec<String> = offers
                .iter()
                .map(|o| format!("{} ({})", o.fourcc, o.description))
                .collect();
            return Err(crate::input_error(format!(
                "{}: does not offer {format} (key camera.format); it offers: {}",
                path.display(),
                if list.is_empty() {
                    "nothing".to_string()
                } else {
                    list.join(", ")
                }
            )));
        };
        let asked = v4l::Format::new(
            config.width,
            config.height,
            v4l::FourCC::new(
                &offer
                    .fourcc
                    .as_bytes()
                    .try_into()
                    .unwrap_or(format.fourcc()),
            ),
        );
        let got = device.set_format(&asked).map_err(|e| {
            crate::input_error(format!(
                "{}: cannot set format {fourcc}: {e}",
                path.display()
            ))
        })?;
        if (got.width, got.height) != (config.width, config.height) {
            let sizes: Vec<&str> = offer.sizes.iter().map(|s| s.0.as_str()).collect();
            return Err(crate::input_error(format!(
                "{}: does not offer {format} at {}x{} (keys camera.width, camera.height), the driver chose {}x{}; sizes offered: {}",
                path.display(),
                config.width,
                config.height,
                got.width,
                got.height,
                sizes.join(", ")
            )));
        }
        let bytes_per_pixel = match format {
            PixelFormat::Grey => 1,
            PixelFormat::Yuyv => 2,
            PixelFormat::Rgb24 => 3,
            PixelFormat::Mjpeg => 0,
        };
        let stride = (got.stride as usize).max(config.width as usize * bytes_per_pixel);
        let fps = match device.set_params(&v4l::video::capture::Parameters::with_fps(config.fps)) {
            Ok(params) if params.interval.numerator > 0 && params.interval.denominator > 0 => {
                let fps = params.interval.denominator as f64 / params.interval.numerator as f64;
                if (fps - config.fps as f64).abs() > 0.5 {
                    log::warn!(
                        "camera {}: asked {} fps, the driver gives {fps:.2}",
                        path.display(),
                        config.fps
                    );
                }
                fps
            }
            Ok(_) => config.fps as f64,
            Err(e) => {
                log::warn!(
                    "camera {}: cannot set {} fps: {e}",
                    path.display(),
                    config.fps
                );
                config.fps as f64
            }
        };
        let fd = device.handle().fd();
        apply_controls(fd, path, config)?;
        let mut stream = Stream {
            _device: device,
            fd,
            buffers: Vec::new(),
            stride,
            unqueued: Vec::new(),
            first_frame_pending: true,
            last_buffer_at: Instant::now(),
            fps,
        };
        stream
            .start(config.buffers)
            .map_err(|e| anyhow::anyhow!("{}: cannot start streaming: {e}", path.display()))?;
        Ok(stream)
    }

    fn ioctl<T>(&self, request: v4l::v4l2::vidioc::_IOC_TYPE, arg: &mut T) -> io::Result<()> {
        // SAFETY: every call passes the struct type its request is defined for.
        unsafe { v4l::v4l2::ioctl(self.fd, request, arg as *mut T as *mut c_void) }
    }

    /// REQBUFS, QUERYBUF + mmap per buffer, QBUF all, STREAMON.
    pub(super) fn start(&mut self, count: u32) -> io::Result<()> {
        use v4l::v4l2::vidioc::*;
        // SAFETY: plain data.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.count = count;
        req.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        self.ioctl(VIDIOC_REQBUFS, &mut req)?;
        if req.count < 2 {
            return Err(io::Error::other(format!(
                "the driver gave {} buffers, at least 2 are needed",
                req.count
            )));
        }
        for index in 0..req.count {
            let mut buf = buffer_desc(index);
            self.ioctl(VIDIOC_QUERYBUF, &mut buf)?;
            // SAFETY: maps the buffer the driver just described; unmapped in Drop.
            let ptr = unsafe {
                v4l::v4l2::mmap(
                    std::ptr::null_mut(),
                    buf.length as usize,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd,
                    buf.m.offset as libc::off_t,
                )
            }?;
            self.buffers.push(Mapped {
                ptr: ptr as *mut u8,
                len: buf.length as usize,
            });
        }
        for index in 0..req.count {
            self.ioctl(VIDIOC_QBUF, &mut buffer_desc(index))?;
        }
        let mut kind = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE as i32;
        self.ioctl(VIDIOC_STREAMON, &mut kind)
    }

    /// Waits for a filled buffer; `Ok(false)` on timeout, `Err` when the device failed
    /// (unplugged: POLLERR/POLLHUP, or a fatal streaming error).
    pub(super) fn wait(&self, timeout_ms: u64) -> io::Result<bool> {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd.
        let n = unsafe { libc::poll(&mut pfd, 1, timeout_ms as i32) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            };
        }
        if n == 0 {
            return Ok(false);
        }
        if pfd.revents & libc::POLLIN == 0
            && pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0
        {
            return Err(io::Error::other(format!(
                "the device reports an error (poll revents {:#x})",
                pfd.revents
            )));
        }
        Ok(true)
    }

    /// One filled buffer, or `None` when the driver has no more.
    pub(super) fn dequeue(&mut self) -> io::Result<Option<v4l2_buffer>> {
        let mut buf = buffer_desc(0);
        match self.ioctl(v4l::v4l2::vidioc::VIDIOC_DQBUF, &mut buf) {
            Ok(()) => Ok(Some(buf)),
            Err(e) if e.raw_os_error() == Some(libc::EAGAIN) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Gives a buffer back to the driver. If that fails the frame it held counts as bad and
    /// the buffer is held and queued again on the next poll, so a transient QBUF error costs
    /// one frame, not one buffer for good.
    pub(super) fn queue(&mut self, seq: u64, index: u32, bad: &mut Vec<(u64, String)>) {
        if let Err(e) = self.ioctl(v4l::v4l2::vidioc::VIDIOC_QBUF, &mut buffer_desc(index)) {
            bad.push((
                seq,
                format!("VIDIOC_QBUF of its buffer {index} failed: {e}"),
            ));
            self.unqueued.push((seq, index));
        }
    }

    /// Queues the buffers a failed QBUF left with us; the frames they held are counted already.
    pub(super) fn requeue_held(&mut self) {
        for (seq, index) in std::mem::take(&mut self.unqueued) {
            if self
                .ioctl(v4l::v4l2::vidioc::VIDIOC_QBUF, &mut buffer_desc(index))
                .is_err()
            {
                self.unqueued.push((seq, index));
            }
        }
    }

    /// Why the dequeued buffer cannot be used, if it cannot.
    pub(super) fn check(
        &mut self,
        buf: &v4l2_buffer,
        format: PixelFormat,
        width: u32,
        height: u32,
    ) -> Result<(), String> {
        if std::mem::take(&mut self.first_frame_pending) {
            return Err("first frame after stream-on".into());
        }
        if buf.flags & V4L2_BUF_FLAG_ERROR != 0 {
            return Err("the driver flagged the buffer as erroneous".into());
        }
        let Some(mapped) = self.buffers.get(buf.index as usize) else {
            return Err(format!("the driver returned unknown buffer {}", buf.index));
        };
        let used = buf.bytesused as usize;
        if used == 0 || used > mapped.len {
            return Err(format!("bytesused {used} with a buffer of {}", mapped.len));
        }
        // SAFETY: the driver filled `used` bytes of this mapping and we own the buffer until QBUF.
        let bytes = unsafe { std::slice::from_raw_parts(mapped.ptr, used) };
        match format.frame_len(width, height) {
            Some(tight) => {
                let row = tight / height as usize;
                let needed = self.stride * (height as usize - 1) + row;
                if used < needed {
                    return Err(format!(
                        "{format} frame of {width}x{height} needs {needed} bytes, got {used}"
                    ));
                }
                Ok(())
            }
            None => crate::source::frame::validate(format, width, height, bytes)
                .map_err(|e| e.to_string()),
        }
    }

    /// The frame's bytes: `bytesused` for MJPEG, the rows without stride padding otherwise.
    pub(super) fn copy_out(
        &self,
        buf: &v4l2_buffer,
        format: PixelFormat,
        width: u32,
        height: u32,
    ) -> Vec<u8> {
        let mapped = &self.buffers[buf.index as usize];
        // SAFETY: checked by `check`: bytesused fits the mapping and covers the frame.
        let bytes = unsafe { std::slice::from_raw_parts(mapped.ptr, buf.bytesused as usize) };
        match format.frame_len(width, height) {
            None => bytes.to_vec(),
            Some(tight) => {
                let row = tight / height as usize;
                if self.stride == row {
                    bytes[..tight].to_vec()
                } else {
                    let mut out = Vec::with_capacity(tight);
                    for r in 0..height as usize {
                        out.extend_from_slice(&bytes[r * self.stride..r * self.stride + row]);
                    }
                    out
                }
            }
        }
    }
}

impl Drop for Stream {
    /// STREAMOFF, unmap, free the buffers; a vanished device fails these, which is fine: the
    /// kernel frees everything when the fd closes.
    fn drop(&mut self) {
        let mut kind = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE as i32;
        let _ = self.ioctl(v4l::v4l2::vidioc::VIDIOC_STREAMOFF, &mut kind);
        for m in self.buffers.drain(..) {
            // SAFETY: unmaps a mapping made in `start`, exactly once.
            unsafe { libc::munmap(m.ptr as *mut c_void, m.len) };
        }
        // SAFETY: plain data.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        let _ = self.ioctl(v4l::v4l2::vidioc::VIDIOC_REQBUFS, &mut req);
    }
}
