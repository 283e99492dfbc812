"""The thesis's experiment and its evaluation: configuration (:mod:`.config`), the runs (:mod:`.runner`), the
metrics against reference maps and the true geometry (:mod:`.evaluate`) and the report (:mod:`.report`)."""
