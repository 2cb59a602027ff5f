//! LAS / LAZ 1.0–1.4, point formats 0–10, through the `las` crate.
//!
//! Points are kept as the raw point records of the file (`las::PointData`),
//! so a write back changes exactly the X, Y, Z integers of each record and
//! nothing else; the header (version, point format, scale, offset, GUID,
//! dates, system identifier, ...), every VLR and EVLR and the padding are
//! kept. The `laszip encoded` VLR is dropped and re-created as needed, so
//! LAS → LAZ and LAZ → LAS work by the output extension.
//!
//! A new coordinate that does not fit in an `i32` with the header's scale
//! and offset is an [`Error::Unsupported`] naming the point and the
//! coordinate.
//!
//! Extra bytes: the `EXTRA_BYTES` VLR (`LASF_Spec`, record 4) is parsed
//! (types 1–10 are readable by name; a scale or offset in the descriptor is
//! applied). New fields are appended to every record and described by new
//! 192-byte descriptors (existing undocumented extra bytes get a type-0
//! descriptor first, so offsets stay right).
//!
//! Standard fields by name (see [`crate::io`] for the full list):
//! `intensity`, `return_number`, `number_of_returns`, `classification`,
//! flags, `scan_angle` (degrees), `user_data`, `point_source_id`,
//! `gps_time`, `red`/`green`/`blue`, `nir`, waveform fields.
//!
//! Not kept: the LAS 1.3 "waveform data packets internal" bit and start of
//! waveform data (the `las` crate does not write them).
//!
//! Corrupt files are an [`Error::Malformed`] naming the file and what is
//! wrong, never a panic, an abort or a huge allocation. Before the `las` and
//! `laz` crates see a file, `validate` checks what they would trust: point
//! data against the file length (with overflow-checked arithmetic), every
//! EVLR's length, the laszip VLR's items (known types, right sizes, summing
//! to the record length), the chunk size, the chunk table's offset and
//! chunk count, and, for layered LAZ (formats 6–10), the layer sizes of every
//! chunk (the decoder allocates them). LAZ points are then decoded
//! sequentially (the parallel decoder allocates by chunk-table entries,
//! which cannot be checked without decoding the table), in batches of 65536
//! (a lying point count allocates only what is decoded), and never past the
//! start of the chunk table. The decoder still panics on some damaged data
//! (assertions in `laz`): the panic is caught and reported as corrupt LAZ
//! data. So that the caught panic is not printed, a wrapper around the
//! previous panic hook is installed once, on the first LAZ read; it is
//! silent only for a thread inside the decode and passes every other panic
//! to the previous hook (safe with concurrent users, e.g. parallel tests).
//!
//! One concern a file: [`classes`] (class, returns and withheld of a
//! record), [`header`] (the raw header, offset reads, the
//! crate's errors), [`validate`] (the checks before the crates see a
//! file), [`fields`] (standard fields per point format, extra-bytes
//! descriptors), [`data`] ([`LasData`]: a file read whole), [`coords`]
//! (positions and raw X, Y, Z), [`read`] ([`PointStream`], the whole-file
//! read, the layered parallel decode), [`write`] (the record writer,
//! same-format and cross-format writes), [`map`] ([`LasMap`]: uncompressed
//! LAS memory-mapped, and [`write_patched`]).

mod classes;
mod coords;
mod data;
mod fields;
mod header;
mod map;
mod read;
mod validate;
mod write;

pub(crate) use classes::record_classes;
pub(crate) use coords::record_positions;
pub(crate) use data::LasData;
pub(crate) use fields::header_has_field;
pub(crate) use header::LegacyCounts;
pub use map::{write_patched, LasMap};
pub use read::{for_each_position_batch, point_count};
pub(crate) use read::{for_each_record_batch, read, PointStream};
pub(crate) use write::{write_cross, write_same, SameWriter};
