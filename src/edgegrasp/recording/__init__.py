"""The recording layer: run directories (meta/info.json), MCAP with Foxglove schemas, Parquet tables."""
