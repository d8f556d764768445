"""Running a study: the study file, the runner and its workers, run records and solve outputs, and
the execution grid."""
