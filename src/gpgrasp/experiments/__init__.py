"""Experiments over the whole pipeline: a run of the four stages on one object (``pipeline``),
the paper's tables and figures as resumable cells (``reproduce``, ``executor``, ``tables``,
``figures``), Tables 6 and 7 in one call (``execution_tables``) and the self-contained HTML
report (``report``)."""
