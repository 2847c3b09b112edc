"""Training, evaluation and benchmarking scripts of HMRC (the ``hmrc`` command)."""
