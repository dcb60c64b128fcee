site_name: mlmg
site_description: Multi-layered motion graphs from BVH clips, driven by Motion Script
docs_dir: docs
strict: true
# The site opens from disk (site/index.html) with no network: pages are NAME.html files, not
# folders a browser lists, and the theme uses the system's fonts rather than Google's.
use_directory_urls: false
theme:
  name: material
  font: false
  features:
    - content.code.copy
    - navigation.sections
nav:
  - Home: index.md
  - Guide (your clips in ten minutes): guide.md
  - Importing clips (glTF, FBX): importing.md
  - Motion Script: motion-script.md
  - Export to engines (glTF): export.md
  - The .mlmg file: format.md
  - Bad input: bad-inputs.md
  - Python API: api.md
  - Experiments: experiments.md
  - Measured figures: benchmarks.md
  - Architecture: architecture.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            separate_signature: true
            show_signature_annotations: true
            docstring_style: null
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [src/mlmg/script]
      check_paths: true
validation:
  links:
    not_found: warn
    anchors: warn
