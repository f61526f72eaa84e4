//! The recipes reuse their buffers: once a detector has seen a frame of a size, detecting
//! another frame of that size allocates only the result it hands out. Counted with a global
//! allocator that counts allocations made while this test has counting switched on.

use honeycombd::recipe::{detector, RecipeConfig, Trace};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations of one detection, after `warm_up` frames of the same size.
fn allocations_per_frame(recipe: &str, frames: &[image::GrayImage]) -> usize {
    let mut detect = detector(&RecipeConfig::default(), Some(recipe)).unwrap();
    let mut trace = Trace::default();
    for frame in frames {
        detect.detect(frame, &mut trace);
    }
    // Frames in a different order than seen: steady state, not a replay of the same sizes
    // of every intermediate list.
    let mut most = 0;
    for frame in frames.iter().rev() {
        ALLOCATIONS.store(0, Ordering::Relaxed);
        COUNTING.store(true, Ordering::Relaxed);
        let detection = detect.detect(frame, &mut trace);
        COUNTING.store(false, Ordering::Relaxed);
        assert!(!detection.segments.is_empty());
        most = most.max(ALLOCATIONS.load(Ordering::Relaxed));
        drop(detection);
    }
    most
}

#[test]
fn detection_in_steady_state_allocates_only_its_result() {
    let frames: Vec<_> = (1..=3)
        .map(|seed| honeycombd::tools::synth::render("clean", seed).unwrap().0)
        .collect();
    // The graph result: nodes, edges and segments, one allocation each.
    let graph = allocations_per_frame("graph", &frames);
    assert!(graph <= 3, "graph: {graph} allocations per frame");
    // The paper result: its segments (3 when this test was written).
    let paper = allocations_per_frame("paper", &frames);
    println!("allocations per frame: graph {graph}, paper {paper}");
    assert!(paper <= 3, "paper: {paper} allocations per frame");
}
