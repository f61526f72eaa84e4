//! [`BitImage`]: a binary image stored as bit-packed rows of `u64` words, so that morphology,
//! skeletons and thinning work on 64 pixels per instruction.
//!
//! Layout: row `y` occupies `words_per_row` consecutive words; pixel `x` is bit `x % 64` of word
//! `x / 64` (least significant bit = leftmost pixel). Bits beyond `width` in the last word of a
//! row are always zero: every operation keeps that invariant, so whole-word counts and
//! emptiness tests need no masking.

use image::GrayImage;

/// A binary image with bit-packed rows. A set bit is foreground (255 when converted to grey).
#[derive(Clone, PartialEq, Eq, Default)]
pub struct BitImage {
    width: u32,
    height: u32,
    words_per_row: usize,
    words: Vec<u64>,
}

impl std::fmt::Debug for BitImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "BitImage {}x{}", self.width, self.height)?;
        for y in 0..self.height {
            let row: String = (0..self.width)
                .map(|x| if self.get(x, y) { '#' } else { '.' })
                .collect();
            writeln!(f, "{row}")?;
        }
        Ok(())
    }
}

impl BitImage {
    /// An all-background image.
    pub fn new(width: u32, height: u32) -> BitImage {
        let mut img = BitImage::default();
        img.resize(width, height);
        img
    }

    /// Makes the image `width`×`height` and all background, keeping the allocation when it is
    /// large enough (buffers are reused across frames).
    pub fn resize(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.words_per_row = (width as usize).div_ceil(64);
        super::resize_zeroed(&mut self.words, self.words_per_row * height as usize);
    }

    /// Makes `self` the same size as `other` (all background) unless it already is.
    pub fn match_size(&mut self, other: &BitImage) {
        if self.dimensions() != other.dimensions() {
            self.resize(other.width, other.height);
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn dimensions(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Words per row, including the partly used last word.
    pub fn words_per_row(&self) -> usize {
        self.words_per_row
    }

    /// Mask of the valid bits of a row's last word.
    pub fn last_word_mask(&self) -> u64 {
        match self.width % 64 {
            0 => u64::MAX,
            used => (1u64 << used) - 1,
        }
    }

    /// All words, row after row.
    pub fn words(&self) -> &[u64] {
        &self.words
    }

    /// All words, row after row. Callers must leave the bits beyond `width` zero.
    pub fn words_mut(&mut self) -> &mut [u64] {
        &mut self.words
    }

    /// The words of row `y`.
    pub fn row(&self, y: u32) -> &[u64] {
        let start = y as usize * self.words_per_row;
        &self.words[start..start + self.words_per_row]
    }

    /// The words of row `y`. Callers must leave the bits beyond `width` zero.
    pub fn row_mut(&mut self, y: u32) -> &mut [u64] {
        let start = y as usize * self.words_per_row;
        &mut self.words[start..start + self.words_per_row]
    }

    /// Whether pixel (x, y) is foreground. Panics outside the image.
    pub fn get(&self, x: u32, y: u32) -> bool {
        assert!(x < self.width && y < self.height, "({x},{y}) outside");
        let w = self.words[y as usize * self.words_per_row + x as usize / 64];
        (w >> (x % 64)) & 1 == 1
    }

    /// Sets pixel (x, y) to `value`. Panics outside the image.
    pub fn set(&mut self, x: u32, y: u32, value: bool) {
        assert!(x < self.width && y < self.height, "({x},{y}) outside");
        let w = &mut self.words[y as usize * self.words_per_row + x as usize / 64];
        let bit = 1u64 << (x % 64);
        if value {
            *w |= bit;
        } else {
            *w &= !bit;
        }
    }

    /// Sets every pixel to background.
    pub fn clear(&mut self) {
        self.words.fill(0);
    }

    /// Number of foreground pixels.
    pub fn count_ones(&self) -> u64 {
        self.words.iter().map(|w| w.count_ones() as u64).sum()
    }

    /// True when no pixel is foreground.
    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|&w| w == 0)
    }

    /// Copies `other` into `self`, resizing as needed.
    pub fn copy_from(&mut self, other: &BitImage) {
        self.width = other.width;
        self.height = other.height;
        self.words_per_row = other.words_per_row;
        self.words.clear();
        self.words.extend_from_slice(&other.words);
    }

    /// `self |= other` (union). Panics when the sizes differ.
    pub fn or_assign(&mut self, other: &BitImage) {
        assert_eq!(
            self.dimensions(),
            other.dimensions(),
            "union of unequal sizes"
        );
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
    }

    /// `self &= !other` (set difference, like OpenCV's saturating `subtract` on 0/255
    /// images). Panics when the sizes differ.
    pub fn and_not_assign(&mut self, other: &BitImage) {
        assert_eq!(
            self.dimensions(),
            other.dimensions(),
            "difference of unequal sizes"
        );
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a &= !b;
        }
    }

    /// Foreground pixels as (x, y), in raster order.
    pub fn ones(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        let wpr = self.words_per_row.max(1);
        self.words.iter().enumerate().flat_map(move |(i, &w)| {
            let y = (i / wpr) as u32;
            let x0 = ((i % wpr) * 64) as u32;
            BitIter(w).map(move |b| (x0 + b, y))
        })
    }

    /// A binary image of the pixels of `gray` that are not zero.
    ///
    /// ```
    /// use imageproc::gray_image;
    /// use honeycombd::recipe::vision::binary::BitImage;
    /// let img = BitImage::from_gray(&gray_image!(0, 9; 255, 0));
    /// assert!(!img.get(0, 0) && img.get(1, 0) && img.get(0, 1) && !img.get(1, 1));
    /// ```
    pub fn from_gray(gray: &GrayImage) -> BitImage {
        let mut out = BitImage::new(gray.width(), gray.height());
        for (y, row) in gray.rows().enumerate() {
            for (x, p) in row.enumerate() {
                if p.0[0] != 0 {
                    out.set(x as u32, y as u32, true);
                }
            }
        }
        out
    }

    /// Writes the image as grey (foreground 255, background 0) into `out`, reusing its
    /// allocation when the size is unchanged.
    pub fn to_gray_into(&self, out: &mut GrayImage) {
        if out.dimensions() != self.dimensions() {
            *out = GrayImage::new(self.width, self.height);
        }
        let w = self.width as usize;
        if w == 0 {
            return;
        }
        for (y, dst) in out.as_mut().chunks_exact_mut(w).enumerate() {
            let row = self.row(y as u32);
            for (chunk, &word) in dst.chunks_mut(64).zip(row) {
                for (i, px) in chunk.iter_mut().enumerate() {
                    *px = if (word >> i) & 1 == 1 { 255 } else { 0 };
                }
            }
        }
    }

    /// The image as grey: foreground 255, background 0.
    pub fn to_gray(&self) -> GrayImage {
        let mut out = GrayImage::new(0, 0);
        self.to_gray_into(&mut out);
        out
    }
}

/// Iterates over the positions of the set bits of a word, lowest first.
pub struct BitIter(pub u64);

impl Iterator for BitIter {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        if self.0 == 0 {
            return None;
        }
        let b = self.0.trailing_zeros();
        self.0 &= self.0 - 1;
        Some(b)
    }
}

/// Word `i` of `row` shifted so that bit x holds pixel x-1 (the west neighbour); pixels left
/// of the image read as `outside`.
#[inline]
pub(crate) fn west(row: &[u64], i: usize, outside: bool) -> u64 {
    let carry = if i > 0 {
        row[i - 1] >> 63
    } else {
        outside as u64
    };
    (row[i] << 1) | carry
}

/// Word `i` of `row` shifted so that bit x holds pixel x+1 (the east neighbour); pixels right
/// of the image read as `outside`. `last_mask` marks the valid bits of the last word.
#[inline]
pub(crate) fn east(row: &[u64], i: usize, outside: bool, last_mask: u64) -> u64 {
    if i + 1 < row.len() {
        (row[i] >> 1) | (row[i + 1] << 63)
    } else if outside {
        // The first pixel beyond the width reads as set; bits further right are masked later.
        (row[i] >> 1) | !(last_mask >> 1)
    } else {
        row[i] >> 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use imageproc::gray_image;

    #[test]
    fn set_get_roundtrip_across_word_boundaries() {
        let mut img = BitImage::new(130, 3);
        for &(x, y) in &[(0, 0), (63, 1), (64, 1), (129, 2)] {
            img.set(x, y, true);
        }
        assert_eq!(img.count_ones(), 4);
        assert!(img.get(63, 1) && img.get(64, 1) && img.get(129, 2));
        assert!(!img.get(65, 1));
        let ones: Vec<_> = img.ones().collect();
        assert_eq!(ones, vec![(0, 0), (63, 1), (64, 1), (129, 2)]);
        img.set(64, 1, false);
        assert!(!img.get(64, 1));
        assert_eq!(img.count_ones(), 3);
    }

    #[test]
    fn gray_roundtrip_keeps_every_pixel() {
        let gray = GrayImage::from_fn(70, 5, |x, y| {
            image::Luma([if (x * y) % 3 == 0 { 255 } else { 0 }])
        });
        let bits = BitImage::from_gray(&gray);
        assert_eq!(bits.to_gray(), gray);
        assert_eq!(bits.words_per_row(), 2);
        // Padding bits stay zero.
        for y in 0..5 {
            assert_eq!(bits.row(y)[1] & !bits.last_word_mask(), 0);
        }
    }

    #[test]
    fn union_and_difference() {
        let mut a = BitImage::from_gray(&gray_image!(255, 255, 0; 0, 0, 0));
        let b = BitImage::from_gray(&gray_image!(0, 255, 255; 0, 0, 0));
        let mut u = a.clone();
        u.or_assign(&b);
        assert_eq!(u.to_gray(), gray_image!(255, 255, 255; 0, 0, 0));
        a.and_not_assign(&b);
        assert_eq!(a.to_gray(), gray_image!(255, 0, 0; 0, 0, 0));
        assert!(!a.is_empty());
        a.clear();
        assert!(a.is_empty());
    }

    #[test]
    fn shifted_neighbours_respect_the_outside_value() {
        let mut img = BitImage::new(70, 1);
        img.set(0, 0, true);
        img.set(69, 0, true);
        let row = img.row(0);
        let m = img.last_word_mask();
        // West of pixel 1 is pixel 0; west of pixel 0 is outside.
        assert_eq!(west(row, 0, false) & 0b11, 0b10);
        assert_eq!(west(row, 0, true) & 0b11, 0b11);
        // East of pixel 68 is pixel 69; east of pixel 69 (bit 5 of word 1) is outside.
        assert_eq!((east(row, 1, false, m) >> 4) & 0b11, 0b01);
        assert_eq!((east(row, 1, true, m) >> 4) & 0b11, 0b11);
        // West of word 1's bit 0 is pixel 63 (unset).
        assert_eq!(west(row, 1, true) & 1, 0);
    }
}
