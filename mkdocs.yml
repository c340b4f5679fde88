site_name: ggconv
site_description: Generalized graph convolutions and G-GNNs on 3D meshes
docs_dir: docs
strict: true
nav:
  - The mathematics: paper.md
  - Commands, worked examples: tasks.md
  - Command-line reference: cli.md
  - The layers in your model: api.md
  - API reference: reference.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
markdown_extensions:
  - attr_list
  - toc:
      permalink: true
