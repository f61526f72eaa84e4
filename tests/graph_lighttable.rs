//! The `graph` recipe on a light-table frame (`tests/lighttable/`): faint sub-pixel foils on
//! a bright panel, with the bands of inner face that perspective shows toward the borders.
//! Without the band correction of `fit::correct_band_pull` the nodes sit on the bands' middles,
//! pulled toward the centre (RMS 1.40 px on this frame); the floors hold what it gives now.

use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::truth::Truth;
use std::path::Path;

#[test]
fn light_table_nodes_sit_on_the_top_edges() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/lighttable");
    let truth = Truth::load(&dir.join("paper_2.truth.json")).unwrap();
    let gray = image::open(dir.join("paper_2.png")).unwrap().to_luma8();
    let det = GraphDetector::new(&GraphParams::default()).detect(&gray, &mut Trace::default());
    let m = eval::score(&det, &truth).metrics();
    println!("{m:?}");
    assert!(m.node_f1.unwrap() >= 0.995, "node F1 {:?}", m.node_f1);
    assert!(
        m.node_rms_px.unwrap() <= 0.55,
        "node RMS {:?}",
        m.node_rms_px
    );
    let radial = m.node_radial_px.unwrap();
    assert!(radial.abs() <= 0.1, "mean radial offset {radial:.3} px");
    assert!(
        m.edge_precision.unwrap() >= 0.99,
        "edge P {:?}",
        m.edge_precision
    );
    assert!(m.edge_recall.unwrap() >= 0.99, "edge R {:?}", m.edge_recall);
}
