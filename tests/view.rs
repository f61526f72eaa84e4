//! The operator's view over real sockets: every endpoint, the stream, bad requests (garbage,
//! huge heads, slow clients, too many clients), the token, a client that never reads, and
//! the daemon's wiring end to end.

use honeycombd::recipe::detection::{Detection, Edge, Node};
use honeycombd::sink::stats::Stats;
use honeycombd::sink::{FrameResult, Sink};
use honeycombd::view::{HttpConfig, ViewSink};
use image::GrayImage;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn view(config: HttpConfig) -> ViewSink {
    ViewSink::start_on(&config, "127.0.0.1:0".parse().unwrap(), None, None).unwrap()
}

fn fast() -> HttpConfig {
    HttpConfig {
        listen: "127.0.0.1:0".into(),
        stream_fps: 30.0,
        ..HttpConfig::default()
    }
}

/// A frame whose grey level and nodes depend on `seq`, so pictures of two frames differ.
fn result(seq: u64, width: u32, height: u32) -> FrameResult {
    let gray = GrayImage::from_fn(width, height, |x, y| {
        image::Luma([((x * 7 + y * 3 + seq as u32 * 40) % 200) as u8 + 20])
    });
    let nodes = (0..4)
        .map(|i| Node {
            id: i,
            x: 8.0 + 10.0 * i as f64 + seq as f64 % 5.0,
            y: 12.0,
            degree: 3,
            x_mm: None,
            y_mm: None,
        })
        .collect();
    FrameResult {
        seq,
        timestamp_us: seq * 33_333,
        detection: Detection {
            width,
            height,
            nodes,
            edges: vec![Edge { a: 0, b: 1 }, Edge { a: 1, b: 2 }],
            segments: vec![],
        },
        gray,
        latency_ms: 12.0 + seq as f64,
        confidence: 0.9,
        map_status: honeycombd::map::MapStatus::Fused,
        map_update: None,
        map: std::sync::Arc::new(honeycombd::map::MapSnapshot::default()),
    }
}

struct Response {
    status: u16,
    head: String,
    body: Vec<u8>,
}

impl Response {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

/// Sends `raw` as it is and reads the whole answer (the view closes after each).
fn exchange(addr: SocketAddr, raw: &[u8]) -> Response {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(15))).unwrap();
    // The server may answer (and close) before all of a long request is written.
    let _ = s.write_all(raw);
    let mut all = Vec::new();
    let _ = s.read_to_end(&mut all);
    parse(&all)
}

fn parse(all: &[u8]) -> Response {
    let end = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or_else(|| panic!("no response head in {:?}", String::from_utf8_lossy(all)));
    let head = String::from_utf8_lossy(&all[..end]).into_owned();
    let status = head.split(' ').nth(1).unwrap().parse().unwrap();
    Response {
        status,
        head,
        body: all[end + 4..].to_vec(),
    }
}

fn get(addr: SocketAddr, path: &str) -> Response {
    exchange(
        addr,
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
    )
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no {name} in\n{text}"))
}

#[test]
fn every_endpoint_serves_the_latest_result() {
    let mut sink = view(fast());
    let addr = sink.addr();
    assert_eq!(get(addr, "/snapshot.jpg").status, 503, "no frame yet");
    assert_eq!(get(addr, "/result.json").status, 503);
    for seq in 0..3 {
        sink.accept(&result(seq, 64, 48)).unwrap();
    }
    sink.statistics(&Stats {
        frames_in: 5,
        dropped: 2,
        source_state: honeycombd::source::SourceState::Streaming,
        fps_in: 29.5,
        workers: 2,
        ..Stats::default()
    });

    let page = get(addr, "/");
    assert_eq!(page.status, 200);
    assert!(page.head.contains("text/html"));
    let html = page.text();
    assert!(html.contains("stream.mjpg") && html.contains("metrics"));
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "no external assets"
    );

    let jpg = get(addr, "/snapshot.jpg");
    assert_eq!(jpg.status, 200);
    assert!(jpg.head.contains("image/jpeg"));
    let overlay = image::load_from_memory(&jpg.body).unwrap().to_rgb8();
    assert_eq!(overlay.dimensions(), (64, 48));
    // The first frame was copied (frames are taken at most stream_fps a second); its node
    // 0 is at (8, 12): drawn red.
    let p = overlay.get_pixel(8, 12).0;
    assert!(p[0] > 180 && p[1] < 90 && p[2] < 90, "node pixel {p:?}");

    let png = get(addr, "/snapshot.png");
    assert_eq!(png.status, 200);
    let raw = image::load_from_memory(&png.body).unwrap();
    assert_eq!(raw.color(), image::ColorType::L8, "the raw grey frame");
    assert_eq!(
        raw.to_luma8(),
        result(0, 64, 48).gray,
        "lossless and without overlay"
    );

    let json: serde_json::Value = serde_json::from_slice(&get(addr, "/result.json").body).unwrap();
    assert_eq!(json["seq"], 2, "the newest result");
    assert_eq!(json["timestamp_us"], 66_666);
    assert_eq!(json["nodes"].as_array().unwrap().len(), 4);
    assert_eq!(json["edges"][1]["a"], 1);
    assert_eq!(json["width"], 64);

    let m = get(addr, "/metrics");
    assert_eq!(m.status, 200);
    assert!(m.head.contains("text/plain; version=0.0.4"));
    let text = m.text();
    assert_eq!(metric(&text, "honeycombd_results_total"), 3.0);
    assert_eq!(metric(&text, "honeycombd_frames_in_total"), 5.0);
    assert_eq!(metric(&text, "honeycombd_frames_dropped_total"), 2.0);
    assert_eq!(metric(&text, "honeycombd_input_frames_per_second"), 29.5);
    assert_eq!(metric(&text, "honeycombd_nodes"), 4.0);
    assert_eq!(metric(&text, "honeycombd_walls"), 2.0);
    assert_eq!(metric(&text, "honeycombd_result_seq"), 2.0);
    // Latencies 12, 13 and 14 ms: none up to 10 ms, all up to 20 ms, sum 39 ms.
    let h = "honeycombd_capture_to_sink_latency_seconds";
    assert_eq!(metric(&text, &format!("{h}_bucket{{le=\"0.01\"}}")), 0.0);
    assert_eq!(metric(&text, &format!("{h}_bucket{{le=\"0.02\"}}")), 3.0);
    assert_eq!(metric(&text, &format!("{h}_bucket{{le=\"+Inf\"}}")), 3.0);
    assert_eq!(metric(&text, &format!("{h}_count")), 3.0);
    assert!((metric(&text, &format!("{h}_sum")) - 0.039).abs() < 1e-6);
    assert!(text.contains("honeycombd_source_state{state=\"streaming\"} 1"));
    assert!(!text.contains("honeycombd_fault{"), "{text}");
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let (name, value) = line.rsplit_once(' ').unwrap();
        assert!(value.parse::<f64>().is_ok(), "{line}");
        assert!(name.starts_with("honeycombd_"), "{line}");
    }

    let health = get(addr, "/healthz");
    assert_eq!((health.status, health.text().as_str()), (200, "ok\n"));
    assert_eq!(get(addr, "/nothing").status, 404);
    let head = exchange(addr, b"HEAD /metrics HTTP/1.1\r\n\r\n");
    assert_eq!(head.status, 200);
    assert!(head.body.is_empty(), "HEAD has no body");
}

#[test]
fn healthz_names_what_is_wrong() {
    let mut sink = view(fast());
    let addr = sink.addr();
    sink.accept(&result(0, 32, 32)).unwrap();
    sink.statistics(&Stats {
        source_state: honeycombd::source::SourceState::Lost,
        ..Stats::default()
    });
    let h = get(addr, "/healthz");
    assert_eq!((h.status, h.text().as_str()), (503, "camera lost\n"));
    let m = get(addr, "/metrics").text();
    assert!(
        m.contains("honeycombd_fault{reason=\"camera lost\"} 1"),
        "{m}"
    );

    sink.statistics(&Stats {
        source_state: honeycombd::source::SourceState::Streaming,
        ..Stats::default()
    });
    assert_eq!(get(addr, "/healthz").status, 200);
    // Frames stop coming: after the flow timeout the view says so.
    std::thread::sleep(honeycombd::view::metrics::FLOW_TIMEOUT + Duration::from_millis(300));
    let h = get(addr, "/healthz");
    assert_eq!(h.status, 503);
    assert!(h.text().starts_with("no frames for "), "{}", h.text());

    // A result with no nodes: a warning on the page, not a health failure.
    let mut empty = result(1, 32, 32);
    empty.detection.nodes.clear();
    sink.accept(&empty).unwrap();
    assert_eq!(get(addr, "/healthz").status, 200);
    let m = get(addr, "/metrics").text();
    assert!(
        m.contains("honeycombd_fault{reason=\"no honeycomb in view\"} 1"),
        "{m}"
    );
}

/// Reads one multipart part of an MJPEG stream: its JPEG bytes.
fn next_part(r: &mut BufReader<TcpStream>) -> Vec<u8> {
    let mut length = None;
    loop {
        let mut line = String::new();
        assert!(r.read_line(&mut line).unwrap() > 0, "stream ended");
        let line = line.trim_end();
        if let Some(v) = line.strip_prefix("Content-Length: ") {
            length = Some(v.parse::<usize>().unwrap());
        }
        if line.is_empty() && length.is_some() {
            break;
        }
    }
    let mut jpeg = vec![0; length.unwrap()];
    r.read_exact(&mut jpeg).unwrap();
    jpeg
}

fn open_stream(addr: SocketAddr) -> BufReader<TcpStream> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(b"GET /stream.mjpg HTTP/1.1\r\n\r\n").unwrap();
    let mut r = BufReader::new(s);
    let mut status = String::new();
    r.read_line(&mut status).unwrap();
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    r
}

#[test]
fn the_stream_sends_each_new_picture_and_a_stalled_client_holds_nothing_up() {
    let mut sink = view(fast());
    let addr = sink.addr();
    sink.accept(&result(0, 640, 480)).unwrap();

    // A client that never reads, with the smallest receive buffer: its socket fills at once.
    let stalled = socket_with_small_buffer(addr);
    let mut stalled = stalled;
    stalled
        .write_all(b"GET /stream.mjpg HTTP/1.1\r\n\r\n")
        .unwrap();

    let mut reader = open_stream(addr);
    let first = next_part(&mut reader);
    let started = Instant::now();
    let mut seen = vec![first];
    let mut seq = 1;
    while seen.len() < 3 && started.elapsed() < Duration::from_secs(5) {
        // Frames come no faster than the stream's rate (30/s here), as a camera's would: one
        // sooner than that after the last picture is not copied for the view.
        std::thread::sleep(Duration::from_millis(40));
        sink.accept(&result(seq, 640, 480)).unwrap();
        seq += 1;
        seen.push(next_part(&mut reader));
    }
    assert!(seen.len() >= 3);
    for jpeg in &seen {
        let img = image::load_from_memory(jpeg).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480));
    }
    assert_ne!(seen[0], seen[2], "the picture follows the frames");

    // Hundreds of results while the stalled client's socket is full: the sink never waits.
    let t = Instant::now();
    for s in seq..seq + 300 {
        sink.accept(&result(s, 640, 480)).unwrap();
    }
    let per_result = t.elapsed() / 300;
    assert!(
        per_result < Duration::from_millis(20),
        "accept took {per_result:?} per result with a stalled client"
    );
    // And the reading client still gets the newest picture.
    std::thread::sleep(Duration::from_millis(50));
    sink.accept(&result(seq + 300, 640, 480)).unwrap();
    let newest = get(addr, "/snapshot.jpg").body;
    assert!(
        (0..20).any(|_| next_part(&mut reader) == newest),
        "the stream never showed the newest frame"
    );
    drop(stalled);
}

fn socket_with_small_buffer(addr: SocketAddr) -> TcpStream {
    use std::os::fd::AsRawFd;
    let s = TcpStream::connect(addr).unwrap();
    let size: libc::c_int = 4096;
    // SAFETY: a valid socket and a pointer to an int of the given size.
    unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &size as *const _ as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
    s
}

#[test]
fn garbage_huge_heads_and_other_methods_get_their_status() {
    let sink = view(fast());
    let addr = sink.addr();
    assert_eq!(
        exchange(addr, b"\x16\x03\x01\x02\x00garbage\r\n\r\n").status,
        400
    );
    assert_eq!(
        exchange(addr, b"GET / HTTP/1.1\r\nno colon here\r\n\r\n").status,
        400
    );
    let huge = format!("GET / HTTP/1.1\r\nX-Big: {}\r\n\r\n", "a".repeat(100_000));
    assert_eq!(exchange(addr, huge.as_bytes()).status, 431);
    let many: String = (0..40).map(|i| format!("X-{i}: 1\r\n")).collect();
    assert_eq!(
        exchange(addr, format!("GET / HTTP/1.1\r\n{many}\r\n").as_bytes()).status,
        431
    );
    let post = exchange(addr, b"POST /metrics HTTP/1.1\r\nContent-Length: 0\r\n\r\n");
    assert_eq!(post.status, 405);
    assert!(post.head.contains("Allow: GET, HEAD"));
    assert_eq!(exchange(addr, b"DELETE / HTTP/1.1\r\n\r\n").status, 405);
    // Still serving after all that.
    assert_eq!(get(addr, "/metrics").status, 200);
}

#[test]
fn slow_clients_are_cut_off_and_the_client_limit_holds() {
    let sink = view(HttpConfig {
        max_clients: 2,
        ..fast()
    });
    let addr = sink.addr();
    // Two slowloris clients: a byte now and then, never the end of the head.
    let started = Instant::now();
    let slow: Vec<_> = (0..2)
        .map(|_| {
            std::thread::spawn(move || {
                let mut s = TcpStream::connect(addr).unwrap();
                s.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
                let mut answer = Vec::new();
                for b in b"GET / HTTP/1.1\r\nX-Slow: ".iter().cycle().take(40) {
                    if s.write_all(&[*b]).is_err() {
                        break;
                    }
                    match s.read_to_end(&mut answer) {
                        Ok(_) => break,
                        Err(_) if answer.is_empty() => {}
                        Err(_) => break,
                    }
                }
                (parse(&answer).status, started.elapsed())
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let refused = get(addr, "/metrics");
    assert_eq!(refused.status, 503, "both slots are taken");
    assert!(refused.text().contains("max_clients"));
    for t in slow {
        let (status, after) = t.join().unwrap();
        assert_eq!(status, 408);
        let limit = honeycombd::view::server::HEAD_TIMEOUT;
        assert!(
            after >= limit && after < limit + Duration::from_secs(2),
            "{after:?}"
        );
    }
    // Slots are free again.
    let m = get(addr, "/metrics");
    assert_eq!(m.status, 200);
    assert_eq!(metric(&m.text(), "honeycombd_view_rejected_total"), 1.0);
}

#[test]
fn with_allow_remote_every_request_needs_the_token() {
    let token = "s3cret-t0ken-0123456789";
    let mut sink = view(HttpConfig {
        allow_remote: true,
        token: token.into(),
        ..fast()
    });
    let addr = sink.addr();
    sink.accept(&result(0, 32, 32)).unwrap();
    for path in [
        "/",
        "/metrics",
        "/healthz",
        "/snapshot.jpg",
        "/stream.mjpg",
        "/x",
    ] {
        let r = get(addr, path);
        assert_eq!(r.status, 401, "{path}");
        assert!(r.head.contains("WWW-Authenticate: Bearer"));
        assert_eq!(
            get(addr, &format!("{path}?token=wrong-{token}")).status,
            401
        );
    }
    assert_eq!(get(addr, &format!("/metrics?token={token}")).status, 200);
    assert_eq!(
        get(addr, &format!("/healthz?x=1&token={token}")).status,
        200
    );
    let with_header = format!("GET /result.json HTTP/1.1\r\nAuthorization: Bearer {token}\r\n\r\n");
    assert_eq!(exchange(addr, with_header.as_bytes()).status, 200);
    let wrong = "GET /result.json HTTP/1.1\r\nAuthorization: Bearer nope\r\n\r\n";
    assert_eq!(exchange(addr, wrong.as_bytes()).status, 401);
}

#[test]
fn a_non_local_address_without_allow_remote_is_a_config_error() {
    let err = honeycombd::daemon::config::Config::parse("[http]\nlisten = \"0.0.0.0:8080\"\n")
        .unwrap_err();
    assert!(
        err.contains("http.listen") && err.contains("allow_remote"),
        "{err}"
    );
    let err =
        honeycombd::daemon::config::Config::parse("[http]\nlisten = \"nowhere\"\n").unwrap_err();
    assert!(
        err.contains("http.listen") && err.contains("`nowhere`"),
        "{err}"
    );
}

#[test]
fn the_daemon_serves_the_view_while_it_replays() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("view.toml");
    std::fs::write(
        &config,
        "[http]\nlisten = \"127.0.0.1:0\"\nstream_fps = 10.0\n[pipeline]\nstats_interval_s = 0.5\n",
    )
    .unwrap();
    let recording = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/paper-mjpeg");
    let mut child = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["replay", "--loop", "--realtime", "--config"])
        .arg(&config)
        .arg(&recording)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let addr: SocketAddr = loop {
        let mut line = String::new();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "no view address logged"
        );
        if let Some(rest) = line.split("view: http://").nth(1) {
            break rest.trim().trim_end_matches('/').parse().unwrap();
        }
    };
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    std::thread::sleep(Duration::from_millis(1500));
    let m = get(addr, "/metrics").text();
    let health = get(addr, "/healthz");
    let snapshot = get(addr, "/snapshot.jpg");
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());
    assert!(metric(&m, "honeycombd_results_total") >= 3.0, "{m}");
    assert!(metric(&m, "honeycombd_nodes") > 100.0, "{m}");
    assert!(
        m.contains("honeycombd_source_state{state=\"replay\"} 1"),
        "{m}"
    );
    assert_eq!(health.status, 200, "{}", health.text());
    let img = image::load_from_memory(&snapshot.body).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 960));
}

#[test]
fn the_calibration_in_use_is_shown_and_one_for_another_resolution_is_a_fault() {
    use honeycombd::calib::model::{Camera, Pose};
    use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let calibration = CalibrationConfig {
        camera: Some(Camera::pinhole(1280, 960, 1000.0, 1000.0, 640.0, 480.0)),
        table: Some(Pose::from_rotation(&identity, [0.0, 0.0, 500.0])),
        block_height_mm: 20.0,
        reprojection_rms_px: Some(0.0523),
        ..CalibrationConfig::default()
    };
    let mapping = SharedMapping::new(Mapping::new(&calibration).unwrap());
    let mut sink =
        ViewSink::start_on(&fast(), "127.0.0.1:0".parse().unwrap(), None, Some(mapping)).unwrap();
    let addr = sink.addr();
    sink.accept(&result(0, 64, 48)).unwrap();
    let m = get(addr, "/metrics").text();
    assert!(
        m.contains("honeycombd_calibration_info{form=\"camera model 1280x960\"} 1"),
        "{m}"
    );
    assert_eq!(metric(&m, "honeycombd_block_height_mm"), 20.0);
    assert_eq!(metric(&m, "honeycombd_calibration_rms_px"), 0.0523);
    assert!(
        m.contains("reason=\"calibration for another resolution: the calibration was made for 1280x960 images, the camera delivers 64x48\""),
        "{m}"
    );
}

/// The block map on the picture, as an operator sees it: a still block for 20 frames, then a
/// gantry over the right third for 20 more. The nodes under it must be drawn in the colour
/// of "not seen for 10-99 frames", the others in "seen now", with the legend below; the
/// picture is saved as `view_map_age.png` in the test's target directory to look at.
#[test]
fn the_picture_shades_map_nodes_by_age_and_hidden_ones_are_old() {
    use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
    use honeycombd::map::{BlockMap, MapConfig};
    use honeycombd::recipe::{RecipeConfig, Trace};
    use honeycombd::sink::overlay::AGES;
    use honeycombd::tools::synth::sequence::{Block, Scene};
    let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
    let mut map = BlockMap::new(&MapConfig::default(), mapping.clone());
    let mut detector = honeycombd::recipe::detector(&RecipeConfig::default(), None).unwrap();
    let mut block = Block::new("clean", 3).unwrap();
    let mut sink = ViewSink::start_on(
        &fast(),
        "127.0.0.1:0".parse().unwrap(),
        None,
        Some(mapping.clone()),
    )
    .unwrap();
    let addr = sink.addr();
    let (mut width, mut height) = (0, 0);
    let frames = 40u64;
    for i in 0..frames {
        let hidden = (i >= 20).then(|| {
            let w = f64::from(width);
            [2.0 * w / 3.0, -1.0, w + 1.0, f64::from(height) + 1.0]
        });
        let scene = Scene {
            frame: i,
            occluder: hidden,
            ..Scene::default()
        };
        let (gray, _) = block.render(&scene).unwrap();
        (width, height) = gray.dimensions();
        let mut detection = detector.detect(&gray, &mut Trace::default());
        mapping.current().fill_mm(&mut detection);
        let seen = map.observe(&detection);
        if i == frames - 1 {
            // The view copies a frame at most stream_fps times a second: the last one is due.
            std::thread::sleep(Duration::from_millis(50));
        }
        sink.accept(&FrameResult {
            seq: i,
            timestamp_us: i * 33_333,
            detection,
            gray,
            latency_ms: 10.0,
            confidence: seen.confidence.value,
            map_status: seen.status,
            map_update: seen.update,
            map: map.snapshot().clone(),
        })
        .unwrap();
    }
    let jpeg = get(addr, "/snapshot.jpg");
    assert_eq!(jpeg.status, 200);
    let rgb = image::load_from_memory(&jpeg.body).unwrap().to_rgb8();
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("view_map_age.png");
    rgb.save(&out).unwrap();
    eprintln!("picture: {}", out.display());

    let snapshot = map.snapshot();
    let colour_at = |x: f64, y: f64| {
        // The nearest legend colour to the node's centre pixel (JPEG moves colours a little).
        let p = rgb.get_pixel(x.round() as u32, y.round() as u32).0;
        let d = |c: image::Rgb<u8>| {
            (0..3)
                .map(|k| (i32::from(p[k]) - i32::from(c.0[k])).pow(2))
                .sum::<i32>()
        };
        AGES.iter().min_by_key(|a| d(a.1)).unwrap().2
    };
    let third = 2.0 * f64::from(width) / 3.0;
    // Well clear of the occluder's edge and of the legend in the bottom-left corner.
    let (hidden, open): (Vec<_>, Vec<_>) = snapshot
        .nodes
        .iter()
        // A junction whose walls the frame border cuts may lie a fraction of a pixel outside
        // the picture; it has no pixel to be looked at.
        .filter(|n| {
            n.x_px.round() >= 0.0 && n.x_px.round() < f64::from(width) && n.y_px.round() >= 0.0
        })
        .filter(|n| (n.x_px - third).abs() > 15.0 && n.y_px < f64::from(height) * 0.8)
        .partition(|n| n.x_px > third);
    assert!(
        hidden.len() > 20 && open.len() > 40,
        "{} {}",
        hidden.len(),
        open.len()
    );
    let share = |nodes: &[&honeycombd::map::MapNode], name: &str, age: fn(u32) -> bool| {
        let right = nodes
            .iter()
            .filter(|n| age(n.age_frames) && colour_at(n.x_px, n.y_px) == name)
            .count();
        right as f64 / nodes.len() as f64
    };
    let old = share(&hidden, "10-99", |a| (10..100).contains(&a));
    let fresh = share(&open, "now", |a| a == 0);
    eprintln!("hidden nodes drawn old: {old:.3}, open nodes drawn fresh: {fresh:.3}");
    assert!(old >= 0.95 && fresh >= 0.95, "old {old}, fresh {fresh}");
}
