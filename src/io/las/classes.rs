//! What LiDAR selection rules read from a point record: the ASPRS class,
//! the return number and count, and the withheld flag, straight from the
//! record's bytes (legacy formats 0–5 pack them in bytes 14–15, formats
//! 6–10 in bytes 14–16).

use crate::io::PointClass;

/// Decodes the class fields of one record of point format `format`.
#[inline]
pub(crate) fn record_class(format: u8, rec: &[u8]) -> PointClass {
    if format >= 6 {
        PointClass {
            return_number: rec[14] & 0x0F,
            number_of_returns: rec[14] >> 4,
            withheld: rec[15] & 0x04 != 0,
            class: rec[16],
        }
    } else {
        PointClass {
            return_number: rec[14] & 0x07,
            number_of_returns: (rec[14] >> 3) & 0x07,
            withheld: rec[15] & 0x80 != 0,
            class: rec[15] & 0x1F,
        }
    }
}

/// Sets the class of one record of point format `format` (legacy formats
/// keep the three flag bits beside the five class bits; the class must fit).
#[inline]
pub(crate) fn set_record_class(format: u8, rec: &mut [u8], class: u8) {
    if format >= 6 {
        rec[16] = class;
    } else {
        rec[15] = (rec[15] & 0xE0) | (class & 0x1F);
    }
}

/// The class fields of consecutive records of `len` bytes, into `out`.
pub(crate) fn record_classes(format: u8, len: usize, records: &[u8], out: &mut Vec<PointClass>) {
    out.clear();
    out.extend(records.chunks_exact(len).map(|r| record_class(format, r)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::las::point::{Classification, Format};
    use ::las::{Builder, Point, Writer};

    /// Records written by the `las` crate decode to the fields it was given.
    #[test]
    fn decodes_what_the_las_crate_wrote() {
        for format in [0u8, 1, 3, 6, 7, 8] {
            let mut b = Builder::from((1, if format >= 6 { 4 } else { 2 }));
            b.point_format = Format::new(format).unwrap();
            let header = b.into_header().unwrap();
            let mut w = Writer::new(std::io::Cursor::new(Vec::new()), header).unwrap();
            let cases = [(2u8, 1u8, 1u8, false), (5, 2, 3, true), (18, 3, 3, false)];
            for &(class, r, n, withheld) in &cases {
                let class = if format < 6 { class.min(31) } else { class };
                w.write_point(Point {
                    classification: Classification::new(class).unwrap(),
                    return_number: r,
                    number_of_returns: n,
                    is_withheld: withheld,
                    gps_time: Format::new(format).unwrap().has_gps_time.then_some(1.0),
                    color: Format::new(format)
                        .unwrap()
                        .has_color
                        .then(Default::default),
                    nir: Format::new(format).unwrap().has_nir.then_some(0),
                    ..Default::default()
                })
                .unwrap();
            }
            let bytes = w.into_inner().unwrap().into_inner();
            let f = Format::new(format).unwrap();
            let len = f.len() as usize;
            let start = bytes.len() - cases.len() * len;
            let mut out = Vec::new();
            record_classes(format, len, &bytes[start..], &mut out);
            for (got, &(class, r, n, withheld)) in out.iter().zip(&cases) {
                let class = if format < 6 { class.min(31) } else { class };
                assert_eq!(
                    *got,
                    PointClass {
                        class,
                        return_number: r,
                        number_of_returns: n,
                        withheld
                    },
                    "format {format}"
                );
            }
        }
    }
}
