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

/// Makes `buf` hold `len` zeros, reusing its allocation across frames. A buffer that must
/// grow is allocated anew, zeroed by the allocator: fresh pages need no pass over them.
///
/// ```
/// use honeycombd::recipe::vision::resize_zeroed;
/// let mut buf = vec![7u64; 3];
/// resize_zeroed(&mut buf, 2);
/// assert_eq!(buf, [0, 0]);
/// resize_zeroed(&mut buf, 4);
/// assert_eq!(buf, [0, 0, 0, 0]);
/// ```
pub fn resize_zeroed<T: Copy + Default>(buf: &mut Vec<T>, len: usize) {
    if buf.capacity() < len {
        *buf = vec![T::default(); len];
    } else {
        buf.clear();
        buf.resize(len, T::default());
    }
}

/// Makes `buf` `len` long for a caller that then writes every element: like
/// [`resize_zeroed`], but a reused buffer keeps its old contents instead of being cleared.
///
/// ```
/// use honeycombd::recipe::vision::resize_for_overwrite;
/// let mut buf = vec![7u8; 3];
/// resize_for_overwrite(&mut buf, 2);
/// assert_eq!(buf, [7, 7]);
/// resize_for_overwrite(&mut buf, 4);
/// assert_eq!(buf.len(), 4);
/// ```
pub fn resize_for_overwrite<T: Copy + Default>(buf: &mut Vec<T>, len: usize) {
    if buf.capacity() < len {
        *buf = vec![T::default(); len];
    } else {
        buf.resize(len, T::default());
    }
}
