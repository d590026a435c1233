"""The parts of scripts/study.py, the report of a study (see its docstring):
  cases     the fetched files as cases: steady windows, values with 95% limits
  measures  every per-case number of the table
  table     the paper's statements against the measurements, as markdown
  plots     the paper's figures across the cases
Each module takes the names of the ones before it."""
