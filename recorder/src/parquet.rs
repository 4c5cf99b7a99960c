//! Apache Parquet (`.parquet`, what pyarrow, pandas, polars and DuckDB read): one column
//! per recorded signal with the `.npy`'s types (unsigned integers stay unsigned), the
//! units and the run's manifest as file key-value metadata. Written with the Apache Arrow
//! project's `parquet` crate, without Arrow itself or compression codecs: the files are
//! for loading, not archiving, and plain encoding keeps the build small.
use std::path::Path;
use std::sync::Arc;

use ::parquet::data_type::{DoubleType, Int32Type, Int64Type};
use ::parquet::file::metadata::KeyValue;
use ::parquet::file::properties::WriterProperties;
use ::parquet::file::writer::SerializedFileWriter;
use ::parquet::schema::parser::parse_message_type;

use crate::record::{Record, COLUMNS};
use crate::RecorderError;

/// The key of the JSON object of each column's unit.
pub const UNITS_KEY: &str = "piezo_hil.units";
/// The key of the run's `manifest.json`, verbatim.
pub const MANIFEST_KEY: &str = "piezo_hil.manifest";

/// Rows per row group: readers can skip through a long run without holding it whole.
const ROW_GROUP: usize = 1 << 20;

fn schema(extra: &[(&str, &[f64])]) -> String {
    let mut s = String::from("message telemetry {\n");
    for c in COLUMNS {
        let (ty, logical) = match c.dtype {
            "<u8" => ("int64", " (INTEGER(64, false))"),
            "<u4" => ("int32", " (INTEGER(32, false))"),
            _ => ("double", ""),
        };
        s.push_str(&format!("  required {ty} {}{logical};\n", c.name));
    }
    for (name, _) in extra {
        s.push_str(&format!("  required double {name};\n"));
    }
    s.push('}');
    s
}

/// Writes `recs` to `path`, then the `extra` double columns (the run's signals, one
/// value per record), with `units` (JSON, column name → unit) and `manifest` (the run's
/// manifest.json text) as key-value metadata.
pub fn write_parquet(
    path: &Path,
    recs: &[Record],
    extra: &[(&str, &[f64])],
    units: &str,
    manifest: &str,
) -> Result<(), RecorderError> {
    let fail = |e: ::parquet::errors::ParquetError| RecorderError::Format {
        path: path.display().to_string(),
        why: format!("writing Parquet: {e}"),
    };
    if let Some((name, _)) = extra.iter().find(|(_, v)| v.len() != recs.len()) {
        return Err(RecorderError::Format {
            path: path.display().to_string(),
            why: format!("signal {name} does not have one value per record"),
        });
    }
    let schema = Arc::new(parse_message_type(&schema(extra)).map_err(fail)?);
    let props = WriterProperties::builder()
        .set_dictionary_enabled(false)
        .set_created_by(format!("piezo-hil {}", env!("CARGO_PKG_VERSION")))
        .set_key_value_metadata(Some(vec![
            KeyValue::new(UNITS_KEY.to_owned(), units.to_owned()),
            KeyValue::new(MANIFEST_KEY.to_owned(), manifest.to_owned()),
        ]))
        .build();
    let file = std::fs::File::create(path).map_err(|e| RecorderError::io(path, e))?;
    let mut w = SerializedFileWriter::new(file, schema, Arc::new(props)).map_err(fail)?;
    for (g, chunk) in recs.chunks(ROW_GROUP).enumerate() {
        let rows = g * ROW_GROUP..g * ROW_GROUP + chunk.len();
        let mut group = w.next_row_group().map_err(fail)?;
        for c in COLUMNS {
            let mut col = group
                .next_column()
                .map_err(fail)?
                .expect("one column writer per schema column");
            match c.dtype {
                "<u8" => {
                    // Parquet keeps unsigned 64-bit values in INT64's bits; readers undo it
                    // from the INTEGER(64, false) annotation.
                    let v: Vec<i64> = chunk.iter().map(|r| r.seq as i64).collect();
                    col.typed::<Int64Type>().write_batch(&v, None, None)
                }
                "<u4" => {
                    let v: Vec<i32> = chunk.iter().map(|r| u32_of(r, c.name) as i32).collect();
                    col.typed::<Int32Type>().write_batch(&v, None, None)
                }
                _ => {
                    let v: Vec<f64> = chunk.iter().map(|r| f64_of(r, c.name)).collect();
                    col.typed::<DoubleType>().write_batch(&v, None, None)
                }
            }
            .map_err(fail)?;
            col.close().map_err(fail)?;
        }
        for (_, values) in extra {
            let mut col = group
                .next_column()
                .map_err(fail)?
                .expect("one column writer per schema column");
            col.typed::<DoubleType>()
                .write_batch(&values[rows.clone()], None, None)
                .map_err(fail)?;
            col.close().map_err(fail)?;
        }
        group.close().map_err(fail)?;
    }
    w.close().map_err(fail)?;
    Ok(())
}

fn u32_of(r: &Record, name: &str) -> u32 {
    match name {
        "wake_latency" => r.wake_latency,
        "exchange" => r.exchange,
        "compute" => r.compute,
        "sample_to_actuation" => r.sample_to_actuation,
        "flags" => r.flags,
        other => unreachable!("{other} is not a 32-bit column"),
    }
}

fn f64_of(r: &Record, name: &str) -> f64 {
    match name {
        "t" => r.t,
        "r" => r.r,
        "y" => r.y,
        "u" => r.u,
        "e" => r.e,
        other => unreachable!("{other} is not a double column"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_has_a_parquet_type_of_its_npy_dtype() {
        let s = schema(&[]);
        for c in COLUMNS {
            assert!(s.contains(&format!(" {}", c.name)), "{s}");
        }
        parse_message_type(&s).unwrap();
    }

    #[test]
    fn a_run_round_trips_through_the_parquet_reader() {
        use ::parquet::file::reader::{FileReader, SerializedFileReader};
        let path = std::env::temp_dir().join(format!("hil-pq-{}.parquet", std::process::id()));
        let recs: Vec<Record> = (0..1000u64)
            .map(|k| Record {
                seq: u64::MAX - k,
                t: k as f64 * 1e-4,
                r: 1.0,
                y: if k == 7 { f64::NAN } else { 0.5 },
                u: -2.0,
                e: 0.5,
                wake_latency: u32::MAX,
                exchange: 3,
                compute: 4,
                sample_to_actuation: 5,
                flags: 1 << 31,
            })
            .collect();
        let integral: Vec<f64> = (0..1000).map(|k| k as f64).collect();
        write_parquet(
            &path,
            &recs,
            &[("integral", &integral)],
            r#"{"y":"µm"}"#,
            "{}",
        )
        .unwrap();
        let reader = SerializedFileReader::new(std::fs::File::open(&path).unwrap()).unwrap();
        let meta = reader.metadata().file_metadata();
        assert_eq!(meta.num_rows(), 1000);
        let kv = meta.key_value_metadata().unwrap();
        assert!(kv
            .iter()
            .any(|k| k.key == UNITS_KEY && k.value.as_deref() == Some(r#"{"y":"µm"}"#)));
        let rows: Vec<_> = reader.get_row_iter(None).unwrap().collect();
        let first = rows[0].as_ref().unwrap().to_string();
        assert!(first.contains(&format!("seq: {}", u64::MAX)), "{first}");
        assert!(
            first.contains(&format!("wake_latency: {}", u32::MAX)),
            "{first}"
        );
        let _ = std::fs::remove_file(&path);
    }
}
