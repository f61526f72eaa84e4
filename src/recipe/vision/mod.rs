//! The image stages recipes are made of, as plain functions over grey images and bit-packed
//! binary images ([`binary::BitImage`]): binarisation, morphology and the
//! morphological skeleton, thinning, Canny edges and the probabilistic Hough transform. Each
//! writes into caller-provided buffers so that a detector reuses them across frames.

pub mod binary;
pub mod canny;
pub mod hough;
pub mod morphology;
pub mod thinning;
pub mod threshold;
