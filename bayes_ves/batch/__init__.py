"""Batches: many curves fitted into one folder, with a manifest, resumable (:func:`~bayes_ves.batch.run.fit_many`).

Rule: imports ``inference``, ``results``, ``curves`` and below; the command line builds on it.
"""
