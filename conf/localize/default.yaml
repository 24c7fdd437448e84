# Goal localisation (pipeline/eval/config.py: LocalizeConfig).
top_k: 5
methods: [lagmemo, vlmaps]   # lagmemo = the memory input, named from its attrs
object_template: "{}"        # text encoded for an object goal; {} = its query words (never the category)
