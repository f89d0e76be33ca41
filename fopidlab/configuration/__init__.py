"""The YAML config schema: a study's loop (plant, nonlinearities, controller) and simulation settings.

Schema (every key is checked; unknown keys are rejected at every level, and the message lists the allowed
ones)::

    name: backlash_open_loop        # optional, default: the file's stem (output folder runs/<name>/)
    description: "..."              # optional free text
    study: simulate                 # optional, one of STUDY_SECTIONS (default simulate)
    plant:                          # required; one of plants.REGISTRY
      type: dc_motor                #   dc_motor: R_A, L_A, K_A, K_B, K_T, K_PO, J, B, n, delay (Table 1)
                                    #   transfer_function: num, den (required), delay
                                    #   arx: a: [1, a1, a2], b: [b0, b1, b2], ts (required), delay_samples
    nonlinearity:                   # optional: one mapping or a list (applied in order, between controller
      type: backlash                #   and plant); one of nonlinearities.REGISTRY
      H: 0.05
      k: 1
    controller:                     # optional (default type: none); one of controllers.REGISTRY
      type: fopid                   #   none | pid: kp, ki, kd, N_F, derivative_on
      kp: 3.8581                    #   fopid: kp, ki, kd, lam, mu, N_F, derivative_on,
      ...                           #          approximation: {method: oustaloup, N: 5, band: [1e-3, 1e3]}
    simulation:                     # optional; defaults from fopidlab.sim.engine (t_final 20 s, dt 1e-3 s,
      t_final: 20                   #   unit step)
      dt: 1.0e-3
      reference: step               #   step | zero | ramp | {type: step, amplitude, time}
      amplitude: 1                  #   | {type: ramp, slope, time} | {csv: FILE, column: r, ...}
      initial_output: 0
      disturbances:                 #   steps: at input (the plant's input) or output
        - {at: input, time: 5, amplitude: 0.2}
      noise: {std: 0.01, seed: 1}   #   measurement noise on the fed-back y

The plant and controller keys are not listed here a second time: they are the constructor fields of the
registered classes (``dataclasses.fields`` and their type annotations), so registering a new kind (a future
``discrete_fopid``) makes it loadable with no change to this file. Value constraints (``N_F > 0``, a band
``0 < w_low < w_high``, ``H >= 0`` ...) are the library classes' own checks; this module checks types
(a bool is not a number; an int is accepted for a float), required and unknown keys, and turns every error
into one line naming the file, the line and the field::

    configs/x.yaml:12: plant.den: must be a non-empty list of numbers

Studies: :data:`~fopidlab.configuration.registry.STUDY_SECTIONS` maps a study name to the extra top-level
sections it accepts (section name -> parser ``(value, path) -> parsed``); the parsed sections end up in
:attr:`Config.sections`. The studies (``fopidlab/studies/<name>.py``) register themselves with
:func:`~fopidlab.configuration.registry.register_study` when imported; :mod:`fopidlab.studies` imports
every one of them (an explicit list), and :mod:`fopidlab.config`, the public entry, imports
:mod:`fopidlab.studies`: the studies depend on this package, never the reverse.

Modules: ``yaml_lines`` (the loader, line tracking, error location), ``fields`` (typed fields, unknown
keys, plug-in classes from their fields), ``builders`` (loop, simulation settings, reference CSV, sizes),
``registry`` (the studies' sections), ``sweep_spec`` (the ``sweep:`` section and its points),
``document`` (:class:`Config`, :func:`load_config`), ``keydocs`` (the schema's documentation). This
``__init__`` imports nothing (a submodule import runs it first).

The schema documents itself (``fopidlab schema``, :mod:`fopidlab.schema`): :func:`schema_sections` lists
every section from the declarations the validators use -- a plug-in class's fields (their annotations and
defaults) with the one-line meanings of its ``param_docs``, :data:`COMMON_KEYS` and :data:`SIMULATION_KEYS`
with :data:`COMMON_DOCS` and :data:`SIMULATION_DOCS`, and each study section as its module documents it
beside its parser (:func:`document_section`). A key added to a declaration is listed at once (with an empty
meaning until documented, which the tests refuse); the README's schema section is regenerated with
``fopidlab schema --readme README.md``.

YAML: the loader is ``yaml.SafeLoader`` plus line tracking, duplicate-key rejection, YAML 1.2 numbers
(``1e-3`` is a number, ``010`` is 10, ``1:30`` is a string: not what PyYAML's YAML 1.1 resolvers make of
them) and the size limits of :mod:`fopidlab.limits` (document bytes, nodes after alias expansion).
"""
