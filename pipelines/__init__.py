"""Pipelines and the ``edgeparts`` command line (``edgeparts.pipelines``)."""
