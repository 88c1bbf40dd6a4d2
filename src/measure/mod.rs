//! Pure readers and measurement: measured data in, flows and curves out. Readers take
//! `Read`/`Seek`, never paths, so the service and the CLI feed them the same way.

pub mod csv;
