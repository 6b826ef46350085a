"""Reading results: the paper's scores (normalisation, IQM with bootstrap intervals,
:mod:`~ppocma.analysis.scores`) and the multi-seed studies of the quadratic
(:mod:`~ppocma.analysis.study`)."""
