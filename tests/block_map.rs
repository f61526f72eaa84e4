//! The block map on a synthetic sequence with exact truth, through the real detector: a still
//! block under sensor noise (positions fused, ids kept), a gantry sweeping over 30 % of the
//! view (no node lost, none added), a frame of blurred noise (flagged, map unchanged), the
//! block moved and a new block (new maps). Short versions of what `honeycombd bench --map`
//! measures over long sequences.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::map::{BlockMap, MapConfig, MapSnapshot, MapStatus};
use honeycombd::recipe::detection::Detection;
use honeycombd::recipe::{detector, Detect, RecipeConfig, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::synth::sequence::{noisy, occluder_sweep, Block, Scene};
use honeycombd::tools::truth::Truth;
use image::GrayImage;
use std::collections::HashMap;

/// The map id of each truth node (matched as `eval` matches, within its radius).
fn ids_by_truth(map: &MapSnapshot, truth: &Truth) -> HashMap<u32, u32> {
    let r = eval::node_radius(truth);
    let mut ids = HashMap::new();
    for t in &truth.nodes {
        let near = map
            .nodes
            .iter()
            .map(|n| ((n.x_px - t.x).hypot(n.y_px - t.y), n.id))
            .filter(|(d, _)| *d <= r)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, id)) = near {
            ids.insert(t.id, id);
        }
    }
    ids
}

fn detect(det: &mut dyn Detect, img: &GrayImage) -> Detection {
    det.detect(img, &mut Trace::timings_only())
}

fn frame_of_noise(img: &GrayImage) -> Detection {
    detect(&mut *detector(&RecipeConfig::default(), None).unwrap(), img)
}

#[test]
fn a_block_through_noise_a_sweeping_gantry_a_move_and_a_new_block() {
    let config = MapConfig {
        new_map_frames: 3,
        ..MapConfig::default()
    };
    let mapping = Mapping::new(&CalibrationConfig::default()).unwrap();
    let mut map = BlockMap::new(&config, SharedMapping::new(mapping));
    let mut det: Box<dyn Detect> = detector(&RecipeConfig::default(), None).unwrap();
    let mut block = Block::new("paper", 1).unwrap();
    let mut frame = |block: &mut Block, scene: &Scene| {
        let (img, truth) = block.render(scene).unwrap();
        (detect(&mut *det, &img), truth)
    };

    // A still block under sensor noise: after 30 frames the fused map beats a single frame
    // against truth (`cargo bench --bench map` measures 0.415 on this block, issue 14's
    // target is 0.6; what is left is the detector's per-node bias, 0.10 px against a
    // frame-to-frame scatter of 0.19 px).
    let mut single = eval::ImageScore::default();
    let mut truth = None;
    for i in 0..30 {
        let (d, t) = frame(&mut block, &noisy(i));
        single.add(&eval::score(&d, &t));
        let seen = map.observe(&d);
        assert_eq!(
            seen.status,
            MapStatus::Fused,
            "frame {i}: {:?}",
            seen.confidence
        );
        assert!(
            seen.confidence.value > 0.8,
            "frame {i}: {:?}",
            seen.confidence
        );
        // Nodes and walls join in the third frame that saw them: version 1, whole.
        match i {
            0 | 1 => assert!(seen.update.is_none()),
            2 => assert!(seen
                .update
                .is_some_and(|u| u.delta.is_none() && u.snapshot.version == 1)),
            _ => {}
        }
        truth = Some(t);
    }
    let truth = truth.unwrap();
    let (w, h) = (truth.width, truth.height);
    let fused = eval::score(&map.snapshot().as_detection(w, h), &truth);
    let (single_rms, fused_rms) = (single.node_rms_px().unwrap(), fused.node_rms_px().unwrap());
    assert!(fused.node_f1().unwrap() > 0.995, "{:?}", fused.metrics());
    assert!(
        fused_rms < 0.45 * single_rms,
        "fused {fused_rms} single {single_rms}"
    );
    let before = map.snapshot().clone();
    assert_eq!((before.map_id, before.version > 0), (1, true));
    let ids_before = ids_by_truth(&before, &truth);
    // eval's one-to-one matching: a duplicate or made-up node away from the border is false.
    assert_eq!(fused.nodes_false, 0);

    // A gantry over 30 % of the view sweeps across: every node is hidden for a while.
    let sweep = 8;
    for i in 0..sweep {
        let scene = Scene {
            frame: 100 + i,
            ..occluder_sweep(i, sweep, w, h, 0.3)
        };
        let (d, _) = frame(&mut block, &scene);
        let seen = map.observe(&d);
        assert_eq!(
            seen.status,
            MapStatus::Fused,
            "sweep {i}: {:?}",
            seen.confidence
        );
    }
    let (d, _) = frame(&mut block, &noisy(200));
    map.observe(&d);
    let after = map.snapshot().clone();
    assert_eq!(after.map_id, before.map_id);
    // No node lost, none duplicated, none made up, none added: a junction the frame border
    // cuts through, found in some frames only, stays out of the map.
    let ids_after = ids_by_truth(&after, &truth);
    for (t, id) in &ids_before {
        assert_eq!(ids_after.get(t), Some(id), "truth node {t} changed its id");
    }
    let score = eval::score(&after.as_detection(w, h), &truth);
    assert_eq!(score.nodes_false, 0, "{:?}", score.metrics());
    assert_eq!(after.nodes.len(), before.nodes.len());
    // Away from the border, where every wall of a node is in the view, nodes stay put.
    let inside = |n: &&honeycombd::map::MapNode| {
        n.x_px > 30.0
            && n.y_px > 30.0
            && n.x_px < f64::from(w) - 31.0
            && n.y_px < f64::from(h) - 31.0
    };
    for (a, b) in before
        .nodes
        .iter()
        .zip(&after.nodes)
        .filter(|(a, _)| inside(a))
    {
        assert!(
            (a.x_px - b.x_px).hypot(a.y_px - b.y_px) < 1.0,
            "{a:?} {b:?}"
        );
    }

    // Blurred noise: no honeycomb, flagged, the map as it was.
    let mut noise = GrayImage::new(w, h);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for p in noise.pixels_mut() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        p[0] = (state >> 56) as u8;
    }
    let noise = imageproc::filter::gaussian_blur_f32(&noise, 2.0);
    let d = frame_of_noise(&noise);
    let seen = map.observe(&d);
    assert_eq!(
        seen.status,
        MapStatus::LowConfidence,
        "{} nodes {:?}",
        d.nodes.len(),
        seen.confidence
    );
    assert_eq!(**map.snapshot(), *after);

    // The block moved by 1.4 mm: far from the map, then a new map once frames agree.
    let moved = Scene {
        shift_px: [11.0, 9.0],
        ..Scene::default()
    };
    let mut statuses = Vec::new();
    for i in 0..3 {
        let (d, _) = frame(
            &mut block,
            &Scene {
                frame: 300 + i,
                ..moved
            },
        );
        statuses.push(map.observe(&d).status);
    }
    assert_eq!(
        statuses,
        [
            MapStatus::FarFromMap,
            MapStatus::FarFromMap,
            MapStatus::NewMap
        ]
    );
    assert_eq!((map.snapshot().map_id, map.snapshot().version), (2, 1));

    // Another block.
    let mut other = Block::new("paper", 2).unwrap();
    let mut statuses = Vec::new();
    for i in 0..3 {
        let (d, _) = frame(&mut other, &noisy(i));
        statuses.push(map.observe(&d).status);
    }
    assert_eq!(
        statuses,
        [
            MapStatus::FarFromMap,
            MapStatus::FarFromMap,
            MapStatus::NewMap
        ]
    );
    assert_eq!(map.snapshot().map_id, 3);
}
