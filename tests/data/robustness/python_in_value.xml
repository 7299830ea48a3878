<?xml version="1.0"?>
<scene version="3.0.0">
    <default name="payload" value="__import__('os').system('touch PWNED_value') or 1"/>
    <shape type="rectangle">
        <float name="dummy" value="$payload"/>
    </shape>
</scene>
