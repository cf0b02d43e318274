//! The sweep's table: one row per run, streamed to Parquet (arrow and parquet crates, Snappy)
//! in batches, so that memory stays flat whatever the run count. The file's key-value metadata
//! carries the spec, its fingerprint and the runs the file holds; `merge` joins the parts of a
//! sharded sweep, refusing parts of another spec and overlapping or (unless asked) missing runs.
//! The format, column by column, is in docs/sweeps.md.

use arrow_array::builder::{BooleanBuilder, Float64Builder, StringBuilder, UInt64Builder};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array,
};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Rows per Arrow batch, and per Parquet row group.
pub const BATCH_ROWS: usize = 1024;
const ROW_GROUP_ROWS: usize = 8192;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    U64,
    /// Nullable: no value where the metric does not apply (no contact, no stop).
    F64,
    Bool,
    /// Nullable.
    Str,
}

/// One column: its name, type and unit (kept as the field's `unit` metadata).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Column {
    pub name: String,
    pub kind: Kind,
    pub unit: String,
}

impl Column {
    pub fn new(name: &str, kind: Kind, unit: &str) -> Self {
        Self {
            name: name.to_string(),
            kind,
            unit: unit.to_string(),
        }
    }

    fn field(&self) -> Field {
        let ty = match self.kind {
            Kind::U64 => DataType::UInt64,
            Kind::F64 => DataType::Float64,
            Kind::Bool => DataType::Boolean,
            Kind::Str => DataType::Utf8,
        };
        let nullable = matches!(self.kind, Kind::F64 | Kind::Str);
        let mut f = Field::new(&self.name, ty, nullable);
        if !self.unit.is_empty() {
            f = f.with_metadata(HashMap::from([("unit".to_string(), self.unit.clone())]));
        }
        f
    }
}

/// One value of a row.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    U64(u64),
    F64(Option<f64>),
    Bool(bool),
    Str(Option<String>),
}

impl Cell {
    pub fn empty(kind: Kind) -> Self {
        match kind {
            Kind::U64 => Self::U64(0),
            Kind::F64 => Self::F64(None),
            Kind::Bool => Self::Bool(false),
            Kind::Str => Self::Str(None),
        }
    }
}

/// What a sweep table says of itself (its Parquet key-value metadata).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Meta {
    pub name: String,
    pub base: String,
    /// The spec's text and its fingerprint (FNV-1a of the text).
    pub spec: String,
    /// Where the spec was read (absolute), so its relative paths resolve when a run is
    /// reopened (the studio).
    pub spec_path: String,
    pub fingerprint: String,
    pub total_runs: u64,
    /// The runs this file holds: `first..end`, `rows` of them (all, unless a partial merge).
    pub first_run: u64,
    pub end_run: u64,
    pub rows: u64,
    /// The parameter columns, in order.
    pub parameters: Vec<String>,
    /// `K/N` for a shard, `all`, or `merged`.
    pub part: String,
}

const KEYS: [&str; 11] = [
    "scolio.sweep.name",
    "scolio.sweep.base",
    "scolio.sweep.spec",
    "scolio.sweep.fingerprint",
    "scolio.sweep.total_runs",
    "scolio.sweep.first_run",
    "scolio.sweep.end_run",
    "scolio.sweep.rows",
    "scolio.sweep.parameters",
    "scolio.sweep.part",
    "scolio.sweep.spec_path",
];

impl Meta {
    fn key_values(&self) -> Vec<KeyValue> {
        let values = [
            self.name.clone(),
            self.base.clone(),
            self.spec.clone(),
            self.fingerprint.clone(),
            self.total_runs.to_string(),
            self.first_run.to_string(),
            self.end_run.to_string(),
            self.rows.to_string(),
            self.parameters.join(","),
            self.part.clone(),
            self.spec_path.clone(),
        ];
        let mut kv: Vec<KeyValue> = KEYS
            .iter()
            .zip(values)
            .map(|(k, v)| KeyValue::new(k.to_string(), v))
            .collect();
        kv.push(KeyValue::new(
            "scolio.version".into(),
            env!("CARGO_PKG_VERSION").to_string(),
        ));
        kv
    }

    fn from_key_values(kv: Option<&Vec<KeyValue>>, path: &Path) -> Result<Self, String> {
        let map: HashMap<&str, &str> = kv
            .map(|kv| {
                kv.iter()
                    .filter_map(|k| k.value.as_deref().map(|v| (k.key.as_str(), v)))
                    .collect()
            })
            .unwrap_or_default();
        let get = |k: &str| {
            map.get(k).copied().ok_or_else(|| {
                format!(
                    "{}: not a scolio sweep table (no {k} in its metadata)",
                    path.display()
                )
            })
        };
        let num = |k: &str| -> Result<u64, String> {
            get(k)?
                .parse()
                .map_err(|_| format!("{}: {k} is not a number", path.display()))
        };
        Ok(Self {
            name: get(KEYS[0])?.into(),
            base: get(KEYS[1])?.into(),
            spec: get(KEYS[2])?.into(),
            fingerprint: get(KEYS[3])?.into(),
            total_runs: num(KEYS[4])?,
            first_run: num(KEYS[5])?,
            end_run: num(KEYS[6])?,
            rows: num(KEYS[7])?,
            parameters: get(KEYS[8])?
                .split(',')
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect(),
            part: get(KEYS[9])?.into(),
            spec_path: get(KEYS[10])?.into(),
        })
    }

    pub fn complete(&self) -> bool {
        self.first_run == 0 && self.end_run == self.total_runs && self.rows == self.total_runs
    }
}

/// FNV-1a (64 bits) of the spec's text: which spec a table came from.
pub fn fingerprint(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

fn parquet_error(path: &Path, e: impl std::fmt::Display) -> String {
    format!("{}: {e}", path.display())
}

/// Builders of one batch, column by column.
enum Builder {
    U64(UInt64Builder),
    F64(Float64Builder),
    Bool(BooleanBuilder),
    Str(StringBuilder),
}

impl Builder {
    fn new(kind: Kind) -> Self {
        match kind {
            Kind::U64 => Self::U64(UInt64Builder::with_capacity(BATCH_ROWS)),
            Kind::F64 => Self::F64(Float64Builder::with_capacity(BATCH_ROWS)),
            Kind::Bool => Self::Bool(BooleanBuilder::with_capacity(BATCH_ROWS)),
            Kind::Str => Self::Str(StringBuilder::new()),
        }
    }

    fn push(&mut self, c: &Cell) -> Result<(), ()> {
        match (self, c) {
            (Self::U64(b), Cell::U64(v)) => b.append_value(*v),
            (Self::F64(b), Cell::F64(v)) => b.append_option(*v),
            (Self::Bool(b), Cell::Bool(v)) => b.append_value(*v),
            (Self::Str(b), Cell::Str(v)) => b.append_option(v.as_deref()),
            _ => return Err(()),
        }
        Ok(())
    }

    fn finish(&mut self) -> ArrayRef {
        match self {
            Self::U64(b) => Arc::new(b.finish()),
            Self::F64(b) => Arc::new(b.finish()),
            Self::Bool(b) => Arc::new(b.finish()),
            Self::Str(b) => Arc::new(b.finish()),
        }
    }
}

/// A sweep table being written: rows go in as they come and out in batches. The file is
/// written as `FILE.partial` and renamed when finished, so a sweep that dies leaves no table
/// that looks whole.
pub struct TableWriter {
    path: PathBuf,
    partial: PathBuf,
    columns: Vec<Column>,
    schema: SchemaRef,
    builders: Vec<Builder>,
    pending: usize,
    rows: u64,
    writer: ArrowWriter<File>,
    meta: Meta,
}

impl TableWriter {
    /// Start a table at `path` for `columns`; `meta.rows` is counted as rows are pushed.
    pub fn create(path: &Path, columns: Vec<Column>, meta: Meta) -> Result<Self, String> {
        let schema: SchemaRef = Arc::new(Schema::new(
            columns.iter().map(Column::field).collect::<Vec<_>>(),
        ));
        let mut partial = path.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        let file = File::create(&partial)
            .map_err(|e| format!("{}: cannot write: {e}", partial.display()))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            .build();
        let writer = ArrowWriter::try_new(file, schema.clone(), Some(props))
            .map_err(|e| parquet_error(&partial, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            builders: columns.iter().map(|c| Builder::new(c.kind)).collect(),
            columns,
            schema,
            pending: 0,
            rows: 0,
            writer,
            meta,
        })
    }

    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// Add one row (its cells in the order of the columns).
    pub fn push(&mut self, row: &[Cell]) -> Result<(), String> {
        if row.len() != self.columns.len() {
            return Err(format!(
                "a row of {} cells for {} columns",
                row.len(),
                self.columns.len()
            ));
        }
        for ((b, c), col) in self.builders.iter_mut().zip(row).zip(&self.columns) {
            b.push(c)
                .map_err(|()| format!("column {}: {c:?} is not a {:?}", col.name, col.kind))?;
        }
        self.pending += 1;
        self.rows += 1;
        if self.pending >= BATCH_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    /// Add a batch read from another table of the same columns (merge).
    pub fn push_batch(&mut self, batch: &RecordBatch) -> Result<(), String> {
        self.flush()?;
        let batch = RecordBatch::try_new(self.schema.clone(), batch.columns().to_vec())
            .map_err(|e| parquet_error(&self.partial, e))?;
        self.writer
            .write(&batch)
            .map_err(|e| parquet_error(&self.partial, e))?;
        self.rows += batch.num_rows() as u64;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), String> {
        if self.pending == 0 {
            return Ok(());
        }
        let arrays: Vec<ArrayRef> = self.builders.iter_mut().map(Builder::finish).collect();
        let batch = RecordBatch::try_new(self.schema.clone(), arrays)
            .map_err(|e| parquet_error(&self.partial, e))?;
        self.pending = 0;
        self.writer
            .write(&batch)
            .map_err(|e| parquet_error(&self.partial, e))
    }

    /// Write the footer with the metadata and move the file into place.
    pub fn finish(mut self) -> Result<Meta, String> {
        self.flush()?;
        let mut meta = self.meta.clone();
        meta.rows = self.rows;
        for kv in meta.key_values() {
            self.writer.append_key_value_metadata(kv);
        }
        self.writer
            .close()
            .map_err(|e| parquet_error(&self.partial, e))?;
        std::fs::rename(&self.partial, &self.path)
            .map_err(|e| format!("{}: cannot write: {e}", self.path.display()))?;
        Ok(meta)
    }
}

/// A table's values, column by column.
#[derive(Clone, Debug, PartialEq)]
pub enum Values {
    U64(Vec<u64>),
    F64(Vec<Option<f64>>),
    Bool(Vec<bool>),
    Str(Vec<Option<String>>),
}

impl Values {
    pub fn len(&self) -> usize {
        match self {
            Self::U64(v) => v.len(),
            Self::F64(v) => v.len(),
            Self::Bool(v) => v.len(),
            Self::Str(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row `i` as a number (U64, F64, Bool as 0/1); strings have none.
    pub fn number(&self, i: usize) -> Option<f64> {
        match self {
            Self::U64(v) => Some(v[i] as f64),
            Self::F64(v) => v[i],
            Self::Bool(v) => Some(f64::from(u8::from(v[i]))),
            Self::Str(_) => None,
        }
    }

    pub fn text(&self, i: usize) -> Option<&str> {
        match self {
            Self::Str(v) => v[i].as_deref(),
            _ => None,
        }
    }
}

/// A whole table in memory (the report and the studio read one; 8 bytes a number).
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    pub meta: Meta,
    pub columns: Vec<Column>,
    pub values: Vec<Values>,
}

impl Table {
    pub fn rows(&self) -> usize {
        self.values.first().map_or(0, Values::len)
    }

    pub fn column(&self, name: &str) -> Option<&Values> {
        self.columns
            .iter()
            .position(|c| c.name == name)
            .map(|i| &self.values[i])
    }
}

fn open(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, String> {
    let file = File::open(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| format!("{}: not a Parquet file: {e}", path.display()))
}

fn columns_of(schema: &Schema, path: &Path) -> Result<Vec<Column>, String> {
    schema
        .fields()
        .iter()
        .map(|f| {
            let kind = match f.data_type() {
                DataType::UInt64 => Kind::U64,
                DataType::Float64 => Kind::F64,
                DataType::Boolean => Kind::Bool,
                DataType::Utf8 => Kind::Str,
                other => {
                    return Err(format!(
                        "{}: column {} is {other}, not a sweep column",
                        path.display(),
                        f.name()
                    ));
                }
            };
            let unit = f.metadata().get("unit").cloned().unwrap_or_default();
            Ok(Column {
                name: f.name().clone(),
                kind,
                unit,
            })
        })
        .collect()
}

/// The metadata and columns of a table, without its rows.
pub fn read_meta(path: &Path) -> Result<(Meta, Vec<Column>), String> {
    let b = open(path)?;
    let meta = Meta::from_key_values(b.metadata().file_metadata().key_value_metadata(), path)?;
    let columns = columns_of(b.schema(), path)?;
    Ok((meta, columns))
}

/// Read a whole table.
pub fn read_table(path: &Path) -> Result<Table, String> {
    let b = open(path)?;
    let meta = Meta::from_key_values(b.metadata().file_metadata().key_value_metadata(), path)?;
    let columns = columns_of(b.schema(), path)?;
    let mut values: Vec<Values> = columns
        .iter()
        .map(|c| match c.kind {
            Kind::U64 => Values::U64(Vec::new()),
            Kind::F64 => Values::F64(Vec::new()),
            Kind::Bool => Values::Bool(Vec::new()),
            Kind::Str => Values::Str(Vec::new()),
        })
        .collect();
    let reader = b
        .with_batch_size(BATCH_ROWS * 8)
        .build()
        .map_err(|e| parquet_error(path, e))?;
    for batch in reader {
        let batch = batch.map_err(|e| parquet_error(path, e))?;
        for (v, a) in values.iter_mut().zip(batch.columns()) {
            append(v, a.as_ref()).map_err(|e| parquet_error(path, e))?;
        }
    }
    Ok(Table {
        meta,
        columns,
        values,
    })
}

fn append(v: &mut Values, a: &dyn Array) -> Result<(), &'static str> {
    let any = a.as_any();
    match v {
        Values::U64(out) => {
            let a = any.downcast_ref::<UInt64Array>().ok_or("not u64")?;
            out.extend(a.values().iter().copied());
        }
        Values::F64(out) => {
            let a = any.downcast_ref::<Float64Array>().ok_or("not f64")?;
            out.extend((0..a.len()).map(|i| (!a.is_null(i)).then(|| a.value(i))));
        }
        Values::Bool(out) => {
            let a = any.downcast_ref::<BooleanArray>().ok_or("not bool")?;
            out.extend((0..a.len()).map(|i| a.value(i)));
        }
        Values::Str(out) => {
            let a = any.downcast_ref::<StringArray>().ok_or("not utf8")?;
            out.extend((0..a.len()).map(|i| (!a.is_null(i)).then(|| a.value(i).to_string())));
        }
    }
    Ok(())
}

/// Join the parts of one sweep into `out`, in run order, streaming. Every part must come from
/// the same spec (fingerprint) with the same columns, and no run may be in two parts. Runs
/// missing from every part are refused unless `partial`; then the table says it is partial.
pub fn merge(parts: &[PathBuf], out: &Path, partial: bool) -> Result<Meta, String> {
    if parts.is_empty() {
        return Err("merge needs at least one part".into());
    }
    let mut metas = Vec::with_capacity(parts.len());
    for p in parts {
        let (meta, columns) = read_meta(p)?;
        metas.push((meta, columns, p.clone()));
    }
    let (first, first_cols, first_path) = metas[0].clone();
    for (m, c, p) in &metas[1..] {
        if m.fingerprint != first.fingerprint {
            return Err(format!(
                "{} comes from another sweep spec than {} (fingerprint {} against {})",
                p.display(),
                first_path.display(),
                m.fingerprint,
                first.fingerprint
            ));
        }
        if *c != first_cols {
            return Err(format!(
                "{} has other columns than {}",
                p.display(),
                first_path.display()
            ));
        }
    }
    metas.sort_by_key(|(m, _, _)| m.first_run);
    let mut expected = 0u64;
    let mut missing = 0u64;
    for w in metas.windows(2) {
        if w[1].0.first_run < w[0].0.end_run {
            return Err(format!(
                "{} and {} both hold runs {}..{}",
                w[0].2.display(),
                w[1].2.display(),
                w[1].0.first_run,
                w[0].0.end_run.min(w[1].0.end_run)
            ));
        }
    }
    for (m, _, _) in &metas {
        missing += m.first_run.saturating_sub(expected) + (m.end_run - m.first_run - m.rows);
        expected = m.end_run;
    }
    missing += first.total_runs.saturating_sub(expected);
    if missing > 0 && !partial {
        return Err(format!(
            "{missing} of the sweep's {} runs are in none of the parts (give every shard, or --partial)",
            first.total_runs
        ));
    }
    let meta = Meta {
        first_run: metas[0].0.first_run,
        end_run: metas.last().map_or(0, |m| m.0.end_run),
        rows: 0,
        part: "merged".into(),
        ..first.clone()
    };
    let mut w = TableWriter::create(out, first_cols, meta)?;
    for (_, _, p) in &metas {
        let reader = open(p)?
            .with_batch_size(BATCH_ROWS * 8)
            .build()
            .map_err(|e| parquet_error(p, e))?;
        for batch in reader {
            let batch = batch.map_err(|e| parquet_error(p, e))?;
            w.push_batch(&batch)?;
        }
    }
    w.finish()
}
