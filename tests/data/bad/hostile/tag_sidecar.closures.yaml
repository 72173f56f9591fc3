schema: !!python/name:os.system
