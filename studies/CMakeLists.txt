# mirrorcal::studies: the studies users run (pose selection, mirror angle, shard/merge).
# Linked by the apps and benchmarks only.
mirrorcal_add_library(studies
  SOURCES
    src/plan.cpp
    src/run.cpp
    src/io.cpp
    src/table1.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::pipeline
  PRIVATE_DEPS Threads::Threads)
