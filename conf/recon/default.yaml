# defaults come from the schema in pipeline/; keys set here override them
