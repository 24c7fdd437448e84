# Hydra's default job logging (console on stdout + <run dir>/<job>.log) with a file handler that a full or
# read-only disk never turns into a traceback (pipeline/logfile.py).
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
  file:
    class: pipeline.logfile.TolerantFileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [console, file]

disable_existing_loggers: false
