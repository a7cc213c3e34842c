site_name: swarm-runtime
site_description: Distributed FOV-CBF coverage control for drone swarms over Zenoh, recorded to MCAP
docs_dir: docs
strict: true

theme:
  name: material
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: Light mode}
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - search.highlight
    - content.code.copy

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

plugins:
  - search
  - gen-files:
      scripts:
        - scripts/docs/gen_reference.py
  - literate-nav:
      nav_file: SUMMARY.md
  - section-index
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            show_submodules: false
            filters: ["!^_"]
            heading_level: 1

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - footnotes
  - def_list
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format

nav:
  - Home: index.md
  - Tutorials:
      - tutorials/index.md
      - tutorials/paper-figures.md
      - tutorials/own-scenario.md
      - tutorials/sweep.md
      - tutorials/foxglove.md
      - tutorials/rehearsal-and-flight.md
      - tutorials/foxglove-flight.md
  - How-to guides:
      - how-to/index.md
      - how-to/multi-host.md
      - how-to/dask.md
      - how-to/access-control.md
      - how-to/recover-recording.md
      - how-to/hardware-file.md
      - how-to/hardware-backends.md
      - how-to/fake-vehicles.md
      - how-to/crazyflie.md
      - how-to/px4-mocap-rehearsal.md
  - Explanation:
      - explanation/index.md
      - explanation/method.md
      - explanation/beyond-detected.md
      - explanation/range-row.md
      - explanation/sensing.md
      - explanation/plants.md
      - explanation/dynamics-rows.md
      - explanation/timing.md
      - explanation/compiled-kernels.md
      - explanation/architecture.md
      - Hardware mode: explanation/hardware-mode.md
      - explanation/vehicle-watch.md
      - Departures from DESIGN.md: explanation/design-departures.md
  - Reference:
      - reference/index.md
      - reference/command-line.md
      - reference/cli.md
      - reference/scenario.md
      - reference/sweep.md
      - reference/hardware.md
      - reference/hardware-file.md
      - reference/messages.md
      - reference/imports.md
      - reference/recordings.md
      - reference/library.md
      - Python API: reference/api/
      - reference/dependencies.md
  - Results:
      - results/index.md
      - "Figs. 9-10: the paper-coverage start": results/paper-coverage-start.md
      - The standard sweep: results/standard-sweep.md
      - The range row sweep: results/range-row-sweep.md
      - The sensing sweep: results/sensing-sweep.md
      - Tracks and the estimated model: results/tracks-sweeps.md
      - Sweep throughput: results/sweep-throughput.md
      - Control core: results/control-core.md
      - "Sensing: what it costs": results/sensing-cost.md
      - Engine and ring-12 against 51492ba: results/engine-51492ba.md
      - The compiled engine: results/engine.md
      - "The compiled CBF solve (cbfjit)": results/cbfjit.md
      - "The sensing sweep's tracked variants: profile and kernels": results/tracksjit.md
      - "The lockstep through real processes": results/lockstep.md
      - "The world model and the engine's glue (worldjit)": results/worldjit.md
      - Runtime: results/runtime.md
      - Live view: results/live-view.md
      - Faults, hostile input, access, multi-host: results/robustness.md
      - Plants with dynamics: results/plants.md
      - The speed sweep: results/speed-sweep.md
      - Hardware tests: results/hardware-tests.md
      - Fake flights that hold: results/fly-hold.md
      - The test suite's time: results/suite.md
  - Limitations: limitations.md
