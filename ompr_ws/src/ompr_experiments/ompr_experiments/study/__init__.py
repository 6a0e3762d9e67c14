"""Studies: sweeps, Monte Carlo and gain tuning from one spec file, on a Dask cluster
(docs/studies.md). spec: the file format and its checks; cells: the axes expanded and
keyed; materialise: a cell as files and checked node parameters; cell_run: one cell on a
worker; engine: the Dask client and the streaming of rows; store: DIR's files; report and
tune: `study report` and `study tune`."""
