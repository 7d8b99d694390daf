//! The file under the MCAP writer: it holds what the writer writes in memory and hands it to the
//! file only on [`Write::flush`], which the MCAP writer calls only between records (after
//! finishing a chunk, and at the end of the file). After each flush the file ends in a
//! [`TRAILER`] (an empty Data End, a Footer without a summary and the end magic), so that the file
//! is a complete, unindexed MCAP file at every moment: a SIGKILL of the writer leaves every
//! stream and indexed reader a file it opens and reads to its last whole chunk.
//!
//! Each flush is one positioned write of the new records followed by a new trailer, over the old
//! trailer. A kill can only tear the file inside that one `write` call of the kernel; anywhere
//! else it ends at a record boundary followed by a trailer.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::os::unix::fs::FileExt;

/// The MCAP magic that starts and ends a file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcodes of the MCAP records of the trailer.
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0F;
/// Bytes of [`TRAILER`]: Data End (1 + 8 + 4), Footer (1 + 8 + 8 + 8 + 4), magic.
pub(crate) const TRAILER_LEN: usize = 13 + 29 + 8;

/// The trailer of an unfinished file: a Data End with no data-section CRC (0: not computed), a
/// Footer with no summary section (summary start 0, summary offset start 0, CRC 0), the magic.
/// Readers read it as a file without an index; `mcap recover` rebuilds the index.
pub(crate) const TRAILER: [u8; TRAILER_LEN] = trailer();

const fn trailer() -> [u8; TRAILER_LEN] {
    let mut t = [0u8; TRAILER_LEN];
    t[0] = OP_DATA_END;
    t[1] = 4; // record length, u64 little-endian; the CRC (u32 0) follows
    t[13] = OP_FOOTER;
    t[14] = 20; // record length: summary_start, summary_offset_start (u64 0), summary_crc (u32 0)
    let mut i = 0;
    while i < MAGIC.len() {
        t[TRAILER_LEN - MAGIC.len() + i] = MAGIC[i];
        i += 1;
    }
    t
}

/// The record's file, as the MCAP writer sees it (with seeking disabled it only asks for the
/// stream position).
pub(crate) struct RecordFile {
    file: File,
    /// Bytes the MCAP writer wrote that are on file (the trailer follows them).
    written: u64,
    /// Bytes the MCAP writer wrote since the last flush.
    pending: Vec<u8>,
    /// Whether the file ends in a trailer after `written`.
    trailed: bool,
}

impl RecordFile {
    pub(crate) fn new(file: File) -> Self {
        Self {
            file,
            written: 0,
            pending: Vec::with_capacity(1 << 20),
            trailed: false,
        }
    }

    /// Writes what is pending without a trailer and cuts the file there: for the end of a
    /// finished file, whose own summary and footer the MCAP writer wrote.
    pub(crate) fn close(mut self) -> io::Result<()> {
        self.file.write_all_at(&self.pending, self.written)?;
        self.written += self.pending.len() as u64;
        self.pending.clear();
        self.file.set_len(self.written)?;
        self.file.sync_data()
    }
}

impl Write for RecordFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.pending.extend_from_slice(buf);
        Ok(buf.len())
    }

    /// Hands the pending records and a new trailer to the file in one write over the old
    /// trailer.
    fn flush(&mut self) -> io::Result<()> {
        if self.pending.is_empty() && self.trailed {
            return Ok(());
        }
        let n = self.pending.len() as u64;
        self.pending.extend_from_slice(&TRAILER);
        let result = self.file.write_all_at(&self.pending, self.written);
        self.pending.truncate(n as usize);
        result?;
        self.written += n;
        self.pending.clear();
        self.trailed = true;
        Ok(())
    }
}

impl Seek for RecordFile {
    /// Only the stream position: the offset of the next byte the MCAP writer writes.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.written + self.pending.len() as u64),
            _ => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                "the record's file only appends",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trailer_is_an_empty_data_end_a_footer_without_summary_and_the_magic() {
        let mut stream = Vec::from(&MAGIC[..]);
        // A header record (opcode 1) with an empty profile and library.
        stream.extend_from_slice(&[1, 8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        stream.extend_from_slice(&TRAILER);
        let records: Vec<_> = mcap::read::LinearReader::new(&stream)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert!(matches!(
            records[..],
            [
                mcap::records::Record::Header(_),
                mcap::records::Record::DataEnd(_),
                mcap::records::Record::Footer(mcap::records::Footer {
                    summary_start: 0,
                    summary_offset_start: 0,
                    summary_crc: 0
                })
            ]
        ));
        assert!(mcap::Summary::read(&stream).unwrap().is_none());
    }
}
