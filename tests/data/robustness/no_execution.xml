<?xml version="1.0"?>
<?python import os; os.system("touch PWNED_pi")?>
<!-- nothing here may run: a processing instruction, shell syntax in file names, Python in a value -->
<scene version="3.0.0">
    <default name="payload" value="__import__('os').system('touch PWNED_default')"/>
    <shape type="obj">
        <string name="filename" value="$(touch PWNED_subshell).obj"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="`touch PWNED_backtick`.obj"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="|touch PWNED_pipe"/>
    </shape>
</scene>
