"""Blind comparison sessions (issue 16): designs, stimuli, the SQLite store, simulated observers and the
statistics of what people see.

* :mod:`.design`: conditions (material × source × scene), protocols (2AFC with and without reference,
  rating), balanced or active (:mod:`.active`, ASAP-style) pairs, per-observer seeded randomisation,
  catch and practice trials;
* :mod:`.stimuli`: the stimulus-rendering interface (a callable from a condition's settings to an
  image), the flat-sample renderer over the model registry, distortions, content hashes;
* :mod:`.store`: the session file (SQLite, WAL, one transaction per response, no response twice);
* :mod:`.runner`: making a session (stimuli rendered ahead), one observer's run (resume at the first
  unanswered trial), simulated runs;
* :mod:`.simulate`: Thurstone observers with a per-observer noise, random observers;
* :mod:`.scaling`: Clopper–Pearson, Thurstone Case V to JOD (batched ML, bootstrap over observers),
  Bradley–Terry (``choix``);
* :mod:`.analysis`: screening, scaling per group, the 75 % test, texture similarity and MAE beside;
* :mod:`.report`: the HTML report with SVG plots, CSV export.
"""
