"""The thesis's experiment and its evaluation, in the order the data flows:

* :mod:`.config` the configuration (TOML), :mod:`.plan` the runs it makes;
* :mod:`.truth` the true geometry on the maps' grid, :mod:`.truthfile` its file;
* :mod:`.evaluate` the metrics against reference maps and the true geometry;
* :mod:`.records` the typed records from run to report (:mod:`.keyed` their JSON), :mod:`.folder` the output
  folder that holds them;
* :mod:`.work` one scan, one run; :mod:`.engine` the Dask engine; :mod:`.runner` the tasks and resume;
  :mod:`.aggregate` the tables from the records;
* :mod:`.report` the report.
"""
