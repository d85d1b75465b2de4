"""`lcacc sweep`: a scenario space on Dask (spec -> variants -> in-process runs -> results)."""
