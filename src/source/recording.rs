//! Recordings and the replay source.
//!
//! A recording is a directory holding the camera's own bytes, one file per frame, so a replay
//! goes through the same checks and decoding as live capture:
//!
//! ```text
//! index.tsv               # honeycombd recording 1
//!                         seq  timestamp_us  format  width  height  file          bytes
//!                         0    1500000       YUYV    640    480     00000000.yuyv 614400
//! 00000000.yuyv           raw frame bytes, exactly as the driver filled them
//! 00000000.truth.json     optional ground truth of that frame (see `truth.rs`)
//! ```
//!
//! The index is tab-separated with a version header and a column line; every frame line is
//! written in one piece after its frame file, so a recording cut short by a crash still reads
//! up to its last whole line, and a line cut in the middle is reported, not guessed at.
//!
//! [`Replay`] is the [`Source`] over such a recording, a directory of PNG/JPEG/PGM images or
//! one image. A frame whose bytes are corrupt is [`Next::Bad`] (logged and counted) and the
//! replay goes on; a malformed index or a missing frame file is an error naming the file and
//! line, reported when the replay is opened. A pass in which every frame was bad ends the
//! replay with an error (there is nothing to detect, and a loop would spin), and so does a
//! loop whose sequence numbers would pass `u64::MAX`.

use crate::source::frame::{check_pixels, PixelFormat, RawFrame};
use crate::source::gray::read_image;
use crate::source::{Next, Source, SourceCounters, SourceState};
use crate::tools::truth::Truth;
use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The index file of a recording directory.
pub const INDEX_FILE: &str = "index.tsv";
/// First line of an index: the format and its version.
const HEADER: &str = "# honeycombd recording 1";
/// Second line of an index: the column names.
const COLUMNS: &str = "seq\ttimestamp_us\tformat\twidth\theight\tfile\tbytes";

/// Writes a recording: frame files and the index, one frame at a time.
#[derive(Debug)]
pub struct Writer {
    dir: PathBuf,
    index: std::fs::File,
    frames: u64,
    last_seq: Option<u64>,
}

impl Writer {
    /// Creates `dir` (and its parents) and an empty index in it. A directory that already
    /// holds a recording is refused rather than mixed into.
    pub fn create(dir: &Path) -> anyhow::Result<Writer> {
        std::fs::create_dir_all(dir)
            .map_err(|e| crate::input_error(format!("{}: cannot create: {e}", dir.display())))?;
        let index_path = dir.join(INDEX_FILE);
        let mut index = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&index_path)
            .map_err(|e| {
                crate::input_error(format!("{}: cannot create: {e}", index_path.display()))
            })?;
        index
            .write_all(format!("{HEADER}\n{COLUMNS}\n").as_bytes())
            .with_context(|| format!("{}: cannot write", index_path.display()))?;
        Ok(Writer {
            dir: dir.to_path_buf(),
            index,
            frames: 0,
            last_seq: None,
        })
    }

    /// Appends one frame, with its ground truth when given. Sequence numbers must increase.
    pub fn write(&mut self, frame: &RawFrame, truth: Option<&Truth>) -> anyhow::Result<()> {
        if self.last_seq.is_some_and(|last| frame.seq <= last) {
            anyhow::bail!(
                "recording {}: frame seq {} does not follow seq {}",
                self.dir.display(),
                frame.seq,
                self.last_seq.unwrap_or_default()
            );
        }
        let stem = format!("{:08}", frame.seq);
        let file = format!("{stem}.{}", frame.format.extension());
        let path = self.dir.join(&file);
        std::fs::write(&path, &frame.data)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        if let Some(truth) = truth {
            let path = self.dir.join(format!("{stem}.truth.json"));
            let text = serde_json::to_string(truth)?;
            std::fs::write(&path, text)
                .with_context(|| format!("{}: cannot write", path.display()))?;
        }
        // One write per line, after the frame file: the index never names a file not yet there.
        let line = format!(
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\n",
            frame.seq,
            frame.timestamp_us,
            frame.format.name(),
            frame.width,
            frame.height,
            file,
            frame.data.len()
        );
        self.index
            .write_all(line.as_bytes())
            .with_context(|| format!("{}: cannot write", self.dir.join(INDEX_FILE).display()))?;
        self.frames += 1;
        self.last_seq = Some(frame.seq);
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Flushes the index to disk.
    pub fn finish(self) -> anyhow::Result<()> {
        self.index
            .sync_all()
            .with_context(|| format!("{}: cannot sync", self.dir.join(INDEX_FILE).display()))
    }
}

/// One line of a recording index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub seq: u64,
    pub timestamp_us: u64,
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Frame file name, relative to the recording directory.
    pub file: String,
    /// Size of the frame file the writer recorded.
    pub bytes: u64,
}

/// Reads and checks the index of the recording in `dir`: the header, every line's fields,
/// increasing sequence numbers, and that every frame file exists. Errors name the index file
/// and line.
pub fn read_index(dir: &Path) -> anyhow::Result<Vec<Entry>> {
    let path = dir.join(INDEX_FILE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| crate::input_error(format!("{}: cannot read: {e}", path.display())))?;
    let at = |line: usize, msg: String| {
        crate::input_error(format!("{} line {line}: {msg}", path.display()))
    };
    let mut lines = text
        .split_inclusive('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l));
    match lines.next() {
        Some((_, l)) if l.trim_end() == HEADER => {}
        Some((_, l)) if l.starts_with("# honeycombd recording ") => {
            return Err(at(
                1,
                format!(
                    "unsupported version `{}`, this program reads `{HEADER}`",
                    l.trim_end()
                ),
            ))
        }
        _ => {
            return Err(at(
                1,
                format!("not a recording index: the first line must be `{HEADER}`"),
            ))
        }
    }
    match lines.next() {
        Some((_, l)) if l.trim_end() == COLUMNS => {}
        _ => return Err(at(2, "the second line must name the columns: seq, timestamp_us, format, width, height, file, bytes".into())),
    }
    let mut entries: Vec<Entry> = Vec::new();
    for (number, line) in lines {
        let Some(line) = line.strip_suffix('\n') else {
            return Err(at(
                number,
                "truncated: the index ends in the middle of a line".into(),
            ));
        };
        let fields: Vec<&str> = line.trim_end_matches('\r').split('\t').collect();
        if fields.len() != 7 {
            return Err(at(
                number,
                format!("expected 7 tab-separated fields, found {}", fields.len()),
            ));
        }
        fn number_field<T: std::str::FromStr>(name: &str, value: &str) -> Result<T, String> {
            value
                .parse()
                .map_err(|_| format!("field `{name}`: `{value}` is not a whole number"))
        }
        let parsed = (|| -> Result<Entry, String> {
            let format = PixelFormat::from_name(fields[2]).ok_or_else(|| {
                format!(
                    "field `format`: unknown pixel format `{}` (known: GREY, YUYV, MJPEG, RGB24)",
                    fields[2]
                )
            })?;
            let file = fields[5].to_string();
            if file.is_empty() || file.contains(['/', '\\']) || file.starts_with('.') {
                return Err(format!(
                    "field `file`: `{file}` is not a file name inside the recording"
                ));
            }
            Ok(Entry {
                seq: number_field("seq", fields[0])?,
                timestamp_us: number_field("timestamp_us", fields[1])?,
                format,
                width: number_field("width", fields[3])?,
                height: number_field("height", fields[4])?,
                file,
                bytes: number_field("bytes", fields[6])?,
            })
        })();
        let entry = parsed.map_err(|msg| at(number, msg))?;
        if let Some(prev) = entries.last() {
            if entry.seq <= prev.seq {
                return Err(at(
                    number,
                    format!("seq {} does not follow seq {}", entry.seq, prev.seq),
                ));
            }
        }
        let frame_path = dir.join(&entry.file);
        let problem = match std::fs::metadata(&frame_path) {
            Ok(m) if m.is_file() => None,
            Ok(_) => Some("not a regular file".to_string()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Some("missing frame file".to_string())
            }
            Err(e) => Some(format!("cannot read: {e}")),
        };
        if let Some(problem) = problem {
            return Err(crate::input_error(format!(
                "{}: {problem} (named in {} line {number})",
                frame_path.display(),
                path.display()
            )));
        }
        entries.push(entry);
    }
    if entries.is_empty() {
        return Err(crate::input_error(format!(
            "{}: the recording has no frames",
            path.display()
        )));
    }
    Ok(entries)
}

/// How a replay runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplayOptions {
    /// Deliver frames at their recorded timing instead of as fast as possible.
    pub realtime: bool,
    /// Start again at the end. Sequence numbers and timestamps keep increasing across loops,
    /// so downstream order and latency figures stay meaningful.
    pub looping: bool,
    /// Frames and image files of more pixels are bad frames, refused before they are read.
    pub max_frame_pixels: u64,
}

impl Default for ReplayOptions {
    fn default() -> ReplayOptions {
        ReplayOptions {
            realtime: false,
            looping: false,
            max_frame_pixels: crate::source::frame::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
}

/// One frame of a replay.
#[derive(Debug, Clone)]
enum Item {
    Recorded(Entry),
    Image(PathBuf),
}

/// Replays a recording, a directory of PNG/JPEG/PGM images (in file-name order) or one image.
/// Image files become GREY frames numbered from 0 with no timing, so `realtime` does not slow
/// them down.
#[derive(Debug)]
pub struct Replay {
    /// What was opened, for messages.
    source: PathBuf,
    dir: PathBuf,
    items: Vec<Item>,
    options: ReplayOptions,
    /// Next item to deliver and how many times the whole replay has been delivered.
    position: usize,
    loops: u64,
    /// Added to seq and timestamp per loop.
    seq_span: u64,
    time_span_us: u64,
    /// Wall-clock time and frame timestamp of the first frame, for `realtime`.
    clock_start: Option<(Instant, u64)>,
    counters: SourceCounters,
    ended: bool,
    /// Whether the current pass has delivered a good frame, and why the last bad one was bad.
    good_in_pass: bool,
    last_bad: String,
}

const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "pgm"];

fn is_image_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

impl Replay {
    /// The frame size of a recording, from its index (image files give theirs only when read).
    pub fn recorded_size(&self) -> Option<(u32, u32)> {
        self.items.iter().find_map(|item| match item {
            Item::Recorded(entry) => Some((entry.width, entry.height)),
            Item::Image(_) => None,
        })
    }

    /// Opens `path`: a recording directory (it has an `index.tsv`), a directory of images, or
    /// one image file. Errors name the path, and for recordings the index line.
    pub fn open(path: &Path, options: ReplayOptions) -> anyhow::Result<Replay> {
        let (dir, items) = if path.join(INDEX_FILE).is_file() {
            let entries = read_index(path)?;
            (
                path.to_path_buf(),
                entries.into_iter().map(Item::Recorded).collect(),
            )
        } else if path.is_dir() {
            let listing = std::fs::read_dir(path)
                .map_err(|e| crate::input_error(format!("{}: cannot read: {e}", path.display())))?;
            let mut images = Vec::new();
            for entry in listing {
                let entry = entry.map_err(|e| {
                    crate::input_error(format!("{}: cannot read: {e}", path.display()))
                })?;
                if is_image_file(&entry.path()) && entry.path().is_file() {
                    images.push(entry.path());
                }
            }
            images.sort();
            if images.is_empty() {
                return Err(crate::input_error(format!(
                    "{}: neither a recording (no {INDEX_FILE}) nor a directory of PNG/JPEG/PGM images",
                    path.display()
                )));
            }
            (
                path.to_path_buf(),
                images.into_iter().map(Item::Image).collect(),
            )
        } else if path.is_file() {
            if !is_image_file(path) {
                return Err(crate::input_error(format!(
                    "{}: not a PNG, JPEG or PGM image",
                    path.display()
                )));
            }
            let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
            (dir, vec![Item::Image(path.to_path_buf())])
        } else if path.exists() {
            return Err(crate::input_error(format!(
                "{}: not a recording, an image directory or an image file",
                path.display()
            )));
        } else {
            return Err(crate::input_error(format!(
                "{}: no such file or directory",
                path.display()
            )));
        };
        let (seq_span, time_span_us) = spans(&items);
        Ok(Replay {
            source: path.to_path_buf(),
            dir,
            items,
            options,
            position: 0,
            loops: 0,
            seq_span,
            time_span_us,
            clock_start: None,
            counters: SourceCounters::default(),
            ended: false,
            good_in_pass: false,
            last_bad: String::new(),
        })
    }

    /// Frames in one pass of the replay.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Always false: an empty recording or image directory does not open.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The ground truth of the frame delivered with sequence number `seq` (also in later
    /// loops), when the recording or image directory has a `STEM.truth.json` for it.
    pub fn truth(&self, seq: u64) -> anyhow::Result<Option<Truth>> {
        let Some(item) = self.item_of_seq(seq) else {
            return Ok(None);
        };
        let path = truth_path(&self.dir, item);
        if path.is_file() {
            Truth::load(&path).map(Some)
        } else {
            Ok(None)
        }
    }

    fn item_of_seq(&self, seq: u64) -> Option<&Item> {
        let first = self.first_seq();
        let seq = first + seq.checked_sub(first)? % self.seq_span;
        match &self.items[0] {
            Item::Recorded(_) => self
                .items
                .binary_search_by_key(&seq, |item| match item {
                    Item::Recorded(e) => e.seq,
                    Item::Image(_) => 0,
                })
                .ok()
                .map(|i| &self.items[i]),
            Item::Image(_) => self.items.get(seq as usize),
        }
    }

    fn first_seq(&self) -> u64 {
        match &self.items[0] {
            Item::Recorded(e) => e.seq,
            Item::Image(_) => 0,
        }
    }

    /// Reads the item at `position` as a frame of this loop, or says why it is unusable.
    fn read(&self, position: usize) -> anyhow::Result<Result<RawFrame, (u64, String)>> {
        let loop_seq = self.loops * self.seq_span;
        let loop_time = self.loops * self.time_span_us;
        match &self.items[position] {
            Item::Recorded(entry) => {
                let seq = entry.seq + loop_seq;
                let path = self.dir.join(&entry.file);
                let size = check_pixels(entry.width, entry.height, self.options.max_frame_pixels);
                if let Err(e) = size {
                    return Ok(Err((seq, format!("{}: {e}", path.display()))));
                }
                let data = std::fs::read(&path).map_err(|e| {
                    crate::input_error(format!("{}: cannot read frame file: {e}", path.display()))
                })?;
                if data.len() as u64 != entry.bytes {
                    return Ok(Err((
                        seq,
                        format!(
                            "{}: has {} bytes, the index says {}",
                            path.display(),
                            data.len(),
                            entry.bytes
                        ),
                    )));
                }
                let frame = RawFrame {
                    seq,
                    timestamp_us: entry.timestamp_us + loop_time,
                    format: entry.format,
                    width: entry.width,
                    height: entry.height,
                    data,
                };
                Ok(match frame.validate() {
                    Ok(()) => Ok(frame),
                    Err(e) => Err((seq, format!("{}: {e}", path.display()))),
                })
            }
            Item::Image(path) => {
                let seq = position as u64 + loop_seq;
                Ok(match read_image(path, self.options.max_frame_pixels) {
                    Ok(gray) => Ok(RawFrame {
                        seq,
                        timestamp_us: 0,
                        format: PixelFormat::Grey,
                        width: gray.width(),
                        height: gray.height(),
                        data: gray.into_raw(),
                    }),
                    Err(e) => Err((seq, e)),
                })
            }
        }
    }
}

/// Per-loop increments of seq and timestamp: the recording's span plus one frame interval
/// (a one-frame recording repeats every 100 ms).
fn spans(items: &[Item]) -> (u64, u64) {
    let (Some(Item::Recorded(first)), Some(Item::Recorded(last))) = (items.first(), items.last())
    else {
        return (items.len() as u64, 0);
    };
    let duration = last.timestamp_us.saturating_sub(first.timestamp_us);
    let interval = if items.len() > 1 {
        duration / (items.len() as u64 - 1)
    } else {
        100_000
    };
    // A span that does not fit stops the replay before its first loop (see `next_pass`).
    (
        (last.seq - first.seq).saturating_add(1),
        duration.saturating_add(interval.max(1)),
    )
}

fn truth_path(dir: &Path, item: &Item) -> PathBuf {
    match item {
        Item::Recorded(entry) => {
            let stem = Path::new(&entry.file).file_stem().unwrap_or_default();
            dir.join(format!("{}.truth.json", stem.to_string_lossy()))
        }
        Item::Image(path) => path.with_extension("truth.json"),
    }
}

impl Replay {
    /// At the end of a pass: the end of the replay, or the start of the next loop. A pass
    /// without one good frame is an error, as is a loop whose numbers would not fit.
    fn next_pass(&mut self) -> anyhow::Result<Option<Next>> {
        if !self.good_in_pass {
            return Err(crate::input_error(format!(
                "{}: none of its {} frames could be used; the last: {}",
                self.source.display(),
                self.items.len(),
                self.last_bad
            )));
        }
        if !self.options.looping {
            self.ended = true;
            return Ok(Some(Next::End));
        }
        let loops = self.loops + 1;
        let (last_seq, last_time) = match self.items.last() {
            Some(Item::Recorded(e)) => (e.seq, e.timestamp_us),
            _ => (self.items.len() as u64 - 1, 0),
        };
        let fits = |last: u64, span: u64| loops.checked_mul(span).and_then(|o| o.checked_add(last));
        if fits(last_seq, self.seq_span).is_none() || fits(last_time, self.time_span_us).is_none() {
            return Err(crate::input_error(format!(
                "{}: after {loops} passes the sequence numbers or timestamps of another loop \
                 would pass u64::MAX (last seq {last_seq}); stopping rather than wrapping",
                self.source.display()
            )));
        }
        self.position = 0;
        self.loops = loops;
        self.good_in_pass = false;
        Ok(None)
    }
}

impl Source for Replay {
    fn next(&mut self) -> anyhow::Result<Next> {
        if self.position == self.items.len() {
            if let Some(end) = self.next_pass()? {
                return Ok(end);
            }
        }
        let item_time = match &self.items[self.position] {
            Item::Recorded(e) => Some(e.timestamp_us + self.loops * self.time_span_us),
            Item::Image(_) => None,
        };
        if let (true, Some(time)) = (self.options.realtime, item_time) {
            let (start, start_time) = *self.clock_start.get_or_insert((Instant::now(), time));
            let due = start + Duration::from_micros(time.saturating_sub(start_time));
            let wait = due.saturating_duration_since(Instant::now());
            // Polls return within about a second so the caller can notice a shutdown.
            if wait > Duration::from_secs(1) {
                std::thread::sleep(Duration::from_secs(1));
                return Ok(Next::Idle);
            }
            std::thread::sleep(wait);
        }
        let read = self.read(self.position)?;
        self.position += 1;
        Ok(match read {
            Ok(frame) => {
                self.good_in_pass = true;
                Next::Frame(frame)
            }
            Err((seq, reason)) => {
                log::debug!("replay: frame {seq} is bad: {reason}");
                self.counters.bad += 1;
                self.last_bad.clone_from(&reason);
                Next::Bad { seq, reason }
            }
        })
    }

    fn state(&self) -> SourceState {
        if self.ended {
            SourceState::Ended
        } else {
            SourceState::Replay
        }
    }

    fn counters(&self) -> SourceCounters {
        self.counters
    }

    fn is_live(&self) -> bool {
        self.options.realtime
    }
}
